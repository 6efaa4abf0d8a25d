"""`polewatch cluster`: router, two sharded workers, API on PostgreSQL, N simulated machines."""
from __future__ import annotations

import signal
import threading
from pathlib import Path

import typer

from polewatch import options


def register(app: typer.Typer) -> None:
    @app.command("cluster")
    def cluster(
        db: str = typer.Option("postgresql+psycopg://postgres@127.0.0.1:5432/polewatch_cluster", help="PostgreSQL URL"),
        machines: int = typer.Option(50, min=1, help="simulated edge agents (one process each)"),
        port: int = options.api_port("API port on 127.0.0.1"),
        router: str = options.router(),
        rate: float = typer.Option(1.0, help="simulation pace (1 = real time)"),
        duration: float = typer.Option(None, help="stop by itself after this many seconds"),
        var: Path = typer.Option(Path("var/cluster"), help="logs and edge buffers"),
    ) -> None:
        """Run PoleWatch as separate processes, supervised (a dead process is restarted)."""
        from polewatch.cluster import Cluster, ClusterConfig
        from service.api.auth import create_token
        from service.store.db import init_db, make_engine, session_factory

        cfg = ClusterConfig(db_url=db, router=router, api_port=port, machines=machines, rate=rate, var_dir=var)
        c = Cluster(cfg)
        stop = threading.Event()
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        signal.signal(signal.SIGINT, lambda *_: stop.set())
        c.start()
        engine = make_engine(db)
        init_db(engine)
        with session_factory(engine)() as s:
            token = create_token(s, "admin", "cluster")
            s.commit()
        engine.dispose()
        typer.echo(f"cluster: {len(c.procs)} processes, logs in {var / 'logs'}")
        typer.echo(f"  API    http://127.0.0.1:{port}/   token {token}")
        typer.echo(f"  try    curl -H 'Authorization: Bearer {token}' http://127.0.0.1:{port}/api/v1/state")
        try:
            waited = 0.0
            while not stop.wait(2.0):
                waited += 2.0
                for name in c.watch():
                    typer.echo(f"restarted {name}", err=True)
                if duration is not None and waited >= duration:
                    break
        finally:
            typer.echo("stopping (edges drain first) ...", err=True)
            c.stop()
