"""`polewatch register`: put machines (and points) into the store, for workers run with
``--register known`` (the default), which store frames of known machines only (issue #18)."""
from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    @app.command("register")
    def register_cmd(
        names: list[str] = typer.Argument(..., help="SITE/MACHINE or SITE/MACHINE/POINT, one or more"),
        db: str = typer.Option("sqlite:///var/polewatch.db", help="SQLAlchemy database URL"),
    ) -> None:
        """Register machines so that `polewatch worker --register known` stores their windows."""
        from service.ingest.known import register_machine
        from service.store.db import init_db, make_engine, session_factory

        parsed = []
        for name in names:
            parts = name.split("/")
            if len(parts) not in (2, 3):
                raise typer.BadParameter(f"{name!r} is not SITE/MACHINE or SITE/MACHINE/POINT")
            parsed.append((parts[0], parts[1], parts[2:]))
        engine = make_engine(db)
        init_db(engine)
        try:
            with session_factory(engine)() as s:
                for site, machine, points in parsed:
                    mid = register_machine(s, site, machine, points)
                    typer.echo(f"registered {site}/{machine}{''.join('/' + p for p in points)} (machine id {mid})")
                s.commit()
        except ValueError as exc:
            raise typer.BadParameter(str(exc)) from None
        finally:
            engine.dispose()
