"""`polewatch token create --role ROLE [--name N] [--db URL]`: print a new API bearer token."""
from __future__ import annotations

import typer

from polewatch import options

ROLES_HELP = "viewer (read), operator (ack, shelve), engineer (rules, classes), admin (tokens)"


def register(app: typer.Typer) -> None:
    token_app = typer.Typer(no_args_is_help=True, help="API bearer tokens.")
    app.add_typer(token_app, name="token")

    @token_app.command("create")
    def create(
        role: str = typer.Option(..., help=ROLES_HELP),
        name: str = typer.Option("cli", help="who or what the token is for"),
        db: str = options.db(),
    ) -> None:
        """Create a token and print it (only its hash is stored; this is the one chance to copy it)."""
        from service.api.auth import check_role, create_token
        from service.store.db import init_db, make_engine, session_factory

        try:
            check_role(role)
        except ValueError as exc:
            raise typer.BadParameter(str(exc), param_hint="--role") from None
        engine = make_engine(db)
        try:
            init_db(engine)
            with session_factory(engine)() as session:
                typer.echo(create_token(session, role, name))
        finally:
            engine.dispose()
