"""`polewatch opcua`: OPC UA gateway (machine state, latest poles, alarms as A&C events)."""
from __future__ import annotations

import asyncio
import signal

import typer

from polewatch import options
from polewatch.logs import setup_logging
from schemas.optional import missing_extra


def register(app: typer.Typer) -> None:
    @app.command("opcua")
    def opcua(
        db: str = options.db(),
        endpoint: str = typer.Option("opc.tcp://127.0.0.1:4840/polewatch/", help="OPC UA endpoint to serve"),
        poll: float = typer.Option(0.5, help="store polling period [s]"),
        log_level: str = options.log_level("warning"),
    ) -> None:
        """Serve machine state, poles and alarms to OPC UA clients."""
        try:
            from service.opcua.gateway import Gateway
        except ModuleNotFoundError as exc:
            if exc.name != "asyncua":
                raise
            typer.echo(f"polewatch opcua: {missing_extra('asyncua')}", err=True)
            raise typer.Exit(2) from None
        from service.store.db import make_engine, session_factory

        setup_logging(log_level, zenoh=False)
        gw = Gateway(session_factory(make_engine(db)), endpoint=endpoint, poll_s=poll)

        async def main() -> None:
            stop = asyncio.Event()
            loop = asyncio.get_running_loop()
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, stop.set)
            typer.echo(f"OPC UA gateway on {endpoint}", err=True)
            await gw.run(stop)

        asyncio.run(main())
