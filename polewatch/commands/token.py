"""`polewatch token create|list|revoke`: API bearer tokens from the command line (admin on the host)."""
from __future__ import annotations

from datetime import UTC

import typer

from polewatch import options

ROLES_HELP = "viewer (read), operator (ack, shelve), engineer (rules, classes), admin (tokens)"


def _sessions(db: str):
    from service.store.db import init_db, make_engine, session_factory

    engine = make_engine(db)
    init_db(engine)
    return engine, session_factory(engine)


def register(app: typer.Typer) -> None:
    token_app = typer.Typer(no_args_is_help=True, help="API bearer tokens.")
    app.add_typer(token_app, name="token")

    @token_app.command("create")
    def create(
        role: str = typer.Option(..., help=ROLES_HELP),
        name: str = typer.Option("cli", help="who or what the token is for"),
        expires_in: str = typer.Option(None, help="refused after this long: e.g. 3600, 90s, 15m, 12h, 30d "
                                       "(default: until revoked)"),
        db: str = options.db(),
    ) -> None:
        """Create a token and print it (only its hash is stored; this is the one chance to copy it)."""
        from service.api.auth import check_role, create_token, parse_duration

        try:
            check_role(role)
        except ValueError as exc:
            raise typer.BadParameter(str(exc), param_hint="--role") from None
        try:
            seconds = None if expires_in is None else parse_duration(expires_in)
        except ValueError as exc:
            raise typer.BadParameter(str(exc), param_hint="--expires-in") from None
        engine, sessions = _sessions(db)
        try:
            with sessions() as session:
                typer.echo(create_token(session, role, name, seconds))
        finally:
            engine.dispose()

    @token_app.command("list")
    def list_(db: str = options.db()) -> None:
        """Every token: id, role, name, created, expires, last used, revoked (never the token itself)."""
        from sqlalchemy import select

        from service.store.models import ApiToken

        def t(v) -> str:
            return "-" if v is None else v.strftime("%Y-%m-%dT%H:%M:%SZ")

        engine, sessions = _sessions(db)
        try:
            with sessions() as session:
                for r in session.scalars(select(ApiToken).order_by(ApiToken.id)):
                    typer.echo(f"{r.id}\t{r.role}\t{r.name}\tcreated {t(r.created_at)}\texpires {t(r.expires_at)}\t"
                               f"last used {t(r.last_used_at)}\trevoked {t(r.revoked_at)}")
        finally:
            engine.dispose()

    @token_app.command("revoke")
    def revoke(token_id: int = typer.Argument(..., help="id from `polewatch token list`"),
               db: str = options.db()) -> None:
        """Revoke a token: refused from now on, and its open streams end within a poll period."""
        from datetime import datetime

        from service.store.models import ApiToken

        engine, sessions = _sessions(db)
        try:
            with sessions() as session:
                row = session.get(ApiToken, token_id)
                if row is None:
                    raise typer.BadParameter(f"no token {token_id}")
                if row.revoked_at is None:
                    row.revoked_at = datetime.now(UTC)
                    session.commit()
                typer.echo(f"token {token_id} ({row.role}, {row.name}) revoked at {row.revoked_at:%Y-%m-%dT%H:%M:%SZ}")
        finally:
            engine.dispose()
