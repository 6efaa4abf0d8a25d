"""`polewatch serve`: the HTTP API (REST, SSE, WebSocket, /metrics) on 127.0.0.1 by default."""
from __future__ import annotations

import typer

from polewatch import options
from polewatch.logs import setup_logging


def register(app: typer.Typer) -> None:
    @app.command("serve")
    def serve(
        db: str = options.db(),
        host: str = options.api_host(),
        port: int = options.api_port(),
        connect: list[str] = options.connect(),
        listen: list[str] = typer.Option([], help="Zenoh endpoints to listen on"),
        mode: str = typer.Option("peer", help="Zenoh mode: peer or client"),
        no_zenoh: bool = typer.Option(False, "--no-zenoh", help="no Zenoh session: no agent presence, streams poll the DB"),
        max_body: int = typer.Option(1_048_576, help="largest accepted request body [bytes]"),
        body_timeout: float = typer.Option(20.0, help="a request body must arrive within this long [s] (408)"),
        limit_concurrency: int = typer.Option(1000, min=1, help="open connections and streams at most (503 beyond)"),
        zenoh_config: str = typer.Option(None, help="Zenoh config file of a secured bus (TLS, auth; `polewatch certs`)"),
        log_level: str = options.log_level(),
    ) -> None:
        """Serve the PoleWatch API (create a token first: `polewatch token create --role viewer`)."""
        import uvicorn

        from service.api.app import create_app
        from service.api.settings import Settings

        setup_logging(log_level)
        settings = Settings(db_url=db, zenoh_mode=mode, zenoh_connect=connect, zenoh_listen=listen,
                            presence=not no_zenoh, max_body_bytes=max_body, body_timeout_s=body_timeout,
                            zenoh_config=zenoh_config)
        # Open SSE streams would hold a shutdown forever; give them a few seconds. Idle keep-alive
        # connections close after 5 s; request heads are limited to 16 KiB (h11), bodies by the app.
        uvicorn.run(create_app(settings), host=host, port=port, log_level=log_level, timeout_graceful_shutdown=5,
                    timeout_keep_alive=5, h11_max_incomplete_event_size=16 * 1024,
                    limit_concurrency=limit_concurrency)
