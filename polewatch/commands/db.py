"""`polewatch db ...`: migrate the store, import/export reference classes (classes.json)."""
from __future__ import annotations

from pathlib import Path

import typer

from polewatch import options


def _machine_id(session, machine: str | None) -> int | None:
    if machine is None:
        return None
    from service.store.repository import find_machine

    site, sep, name = machine.partition("/")
    if not sep:
        raise typer.BadParameter(f"{machine!r}: give SITE/MACHINE", param_hint="--machine")
    mid = find_machine(session, site, name)
    if mid is None:
        raise typer.BadParameter(f"no machine {machine!r} in the store", param_hint="--machine")
    return mid


def register(app: typer.Typer) -> None:
    db_app = typer.Typer(no_args_is_help=True, help="The pole store: migrations, reference classes.")
    app.add_typer(db_app, name="db")

    @db_app.command("upgrade")
    def upgrade(db: str = options.db()) -> None:
        """Create or migrate the schema to the newest revision (alembic upgrade head)."""
        from service.store.db import init_db, make_engine

        engine = make_engine(db)
        try:
            init_db(engine)
        finally:
            engine.dispose()
        typer.echo(f"store at {engine.url.render_as_string(hide_password=True)} is at head")

    @db_app.command("classes-import")
    def classes_import(
        path: Path = typer.Argument(..., exists=True, dir_okay=False, help="classes.json (list of ReferenceClass)"),
        machine: str | None = typer.Option(None, help="SITE/MACHINE; default: fleet-wide classes"),
        db: str = options.db(),
    ) -> None:
        """Insert or replace reference classes by name."""
        from service.alarms.classes import load_classes
        from service.alarms.store import save_classes
        from service.store.db import init_db, make_engine, session_factory

        try:
            classes = load_classes(path)
        except ValueError as exc:
            raise typer.BadParameter(str(exc), param_hint="PATH") from None
        engine = make_engine(db)
        try:
            init_db(engine)
            with session_factory(engine)() as s:
                save_classes(s, classes, machine_id=_machine_id(s, machine))
                s.commit()
        finally:
            engine.dispose()
        typer.echo(f"imported {len(classes)} classes: {', '.join(c.name for c in classes)}")

    @db_app.command("classes-export")
    def classes_export(
        path: Path = typer.Argument(..., dir_okay=False, help="classes.json to write"),
        machine: str | None = typer.Option(None, help="SITE/MACHINE (with the fleet-wide classes); default: fleet-wide"),
        db: str = options.db(),
    ) -> None:
        """Write the stored reference classes as classes.json."""
        from service.alarms.classes import dump_classes
        from service.alarms.store import list_classes
        from service.store.db import init_db, make_engine, session_factory

        engine = make_engine(db)
        try:
            init_db(engine)
            with session_factory(engine)() as s:
                classes = list_classes(s, machine_id=_machine_id(s, machine))
        finally:
            engine.dispose()
        dump_classes(classes, path)
        typer.echo(f"wrote {len(classes)} classes to {path}")
