"""`polewatch router`: a Zenoh router from the Python wheel (no zenohd is packaged here)."""
from __future__ import annotations

import signal
import threading
from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("router")
    def router(
        listen: list[str] = typer.Option(["tcp/127.0.0.1:7447"], help="endpoints to listen on"),
        connect: list[str] = typer.Option([], help="other routers to connect to (site to site)"),
        zenoh_config: Path = typer.Option(None, help="Zenoh config file of a secured bus (TLS, auth, access control; `polewatch certs`)"),
    ) -> None:
        """Route between PoleWatch clients and peers (multicast scouting off)."""
        from schemas.bus import open_session

        zs = open_session("router", listen, connect, zenoh_config)
        stop = threading.Event()
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        signal.signal(signal.SIGINT, lambda *_: stop.set())
        typer.echo(f"router {zs.zid()} listening on {', '.join(listen)}", err=True)
        try:
            stop.wait()
        finally:
            zs.close()
