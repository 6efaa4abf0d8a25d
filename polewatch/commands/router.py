"""`polewatch router`: a Zenoh router from the Python wheel (no zenohd is packaged here)."""
from __future__ import annotations

import signal
import threading
from pathlib import Path

import typer

from polewatch import options
from polewatch.logs import setup_logging
from schemas.bus import DEFAULT_ROUTER


def register(app: typer.Typer) -> None:
    @app.command("router")
    def router(
        listen: list[str] = typer.Option([DEFAULT_ROUTER], help="endpoints to listen on"),
        connect: list[str] = typer.Option([], help="other routers to connect to (site to site)"),
        log_level: str = options.log_level(),
        zenoh_config: Path = typer.Option(
            None, help="Zenoh config file of a secured bus (TLS, auth, access control; `polewatch certs`)"),
    ) -> None:
        """Route between PoleWatch clients and peers (multicast scouting off)."""
        from schemas.bus import open_session

        setup_logging(log_level)
        zs = open_session("router", listen, connect, zenoh_config)
        stop = threading.Event()
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        signal.signal(signal.SIGINT, lambda *_: stop.set())
        typer.echo(f"router {zs.zid()} listening on {', '.join(listen)}", err=True)
        try:
            stop.wait()
        finally:
            zs.close()
