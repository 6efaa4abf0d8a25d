"""`polewatch demo`: the whole pipeline in one process on the embedded default."""
from __future__ import annotations

import json
from pathlib import Path

import typer

from polewatch import options
from polewatch.logs import setup_logging


def register(app: typer.Typer) -> None:
    @app.command("demo")
    def demo(
        duration: float = typer.Option(None, help="stop by itself after this many seconds and print a summary"),
        speedup: float = typer.Option(5.0, help="simulated seconds per wall-clock second (a 310 s cycle in ~60 s at 5)"),
        machines: int = typer.Option(3, min=1, max=3, help="simulated machines"),
        port: int = options.api_port("API port on 127.0.0.1"),
        var: Path = typer.Option(Path("var"), help="folder for the SQLite file"),
        model: str = typer.Option("fe", help="simulated rotor: fe (FE model of the seed rig) or jeffcott"),
        diagnoser: bool = typer.Option(True, help="run `polewatch diagnoser` beside it (every run diagnosed)"),
        drain: float = typer.Option(0.0, help="with --duration: then wait up to this many seconds for the "
                                    "queued diagnoses before the summary"),
        log_level: str = options.log_level("warning"),
    ) -> None:
        """Simulated machines -> Zenoh -> RLS worker -> SQLite -> API on http://127.0.0.1:PORT."""
        from polewatch.demo import DemoConfig, run_demo

        setup_logging(log_level)

        def ready(info: dict) -> None:
            typer.echo(f"PoleWatch demo running (Ctrl-C to stop{'' if duration is None else f', or after {duration:g} s'})")
            typer.echo(f"  dashboard  {info['api']}/   (log in with the token below)")
            typer.echo(f"  API        {info['api']}/api/v1/machines   (OpenAPI: {info['api']}/docs)")
            typer.echo(f"  health     {info['api']}/healthz")
            typer.echo(f"  token      {info['token']}")
            typer.echo(f"  try        curl -H 'Authorization: Bearer {info['token']}' {info['api']}/api/v1/machines")
            typer.echo(f"  zenoh      {info['zenoh']}   store {info['db']}")

        cfg = DemoConfig(duration=duration, speedup=speedup, machines=machines, port=port, var_dir=var, model=model,
                         diagnoser=diagnoser, drain_s=drain)
        summary = run_demo(cfg, on_ready=ready)
        typer.echo("summary " + json.dumps(summary.__dict__))
        if summary.windows_published != summary.windows_stored:
            typer.echo(f"ERROR: published {summary.windows_published} != stored {summary.windows_stored}", err=True)
            raise typer.Exit(1)
