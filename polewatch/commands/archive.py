"""`polewatch archive ...`: the transient archive's retention (prune) and what it holds (stats)."""
from __future__ import annotations

import json

import typer

from polewatch import options


def _session(db: str):
    from service.store.db import init_db, make_engine, session_factory

    engine = make_engine(db)
    init_db(engine)
    return engine, session_factory(engine)


def register(app: typer.Typer) -> None:
    archive_app = typer.Typer(no_args_is_help=True, help="The transient archive (window samples): retention, stats.")
    app.add_typer(archive_app, name="archive")

    @archive_app.command("prune")
    def prune_cmd(
        db: str = options.db(),
        keep_days: float = typer.Option(None, "--keep-days", min=0.0, help="delete samples older than this many days"),
        max_mb: float = typer.Option(None, "--max-mb", min=0.0,
                                     help="then delete the oldest until the compressed samples fit this many MB (1e6 B)"),
    ) -> None:
        """Delete archived samples by age and size, oldest first, whole runs at a time; never those of a
        run whose diagnosis is queued or running, nor of a run not closed yet. Prints the result as JSON."""
        from service.store.retention import prune

        if keep_days is None and max_mb is None:
            raise typer.BadParameter("give --keep-days and/or --max-mb")
        engine, sf = _session(db)
        try:
            with sf() as s:
                res = prune(s, keep_days=keep_days, max_bytes=None if max_mb is None else int(max_mb * 1e6))
                s.commit()
        finally:
            engine.dispose()
        typer.echo(json.dumps(res.as_dict()))
        if not res.cap_met:
            typer.echo(f"warning: protected samples ({res.protected_bytes} B) exceed --max-mb {max_mb:g}", err=True)

    @archive_app.command("stats")
    def stats_cmd(db: str = options.db()) -> None:
        """Rows, runs, raw float32 and compressed bytes, protected runs, time span (JSON)."""
        from service.store.retention import archive_stats

        engine, sf = _session(db)
        try:
            with sf() as s:
                st = archive_stats(s)
        finally:
            engine.dispose()
        typer.echo(json.dumps(st.as_dict()))
