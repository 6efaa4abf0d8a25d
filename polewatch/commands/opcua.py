"""`polewatch opcua`: OPC UA gateway (machine state, latest poles, alarms as A&C events).

Basic256Sha256 Sign / SignAndEncrypt only; clients log in with user = API token name, password =
the token (docs/security.md). Without ``--cert``/``--key`` a self-signed application certificate
is made once under ``var/opcua/`` and reused.
"""
from __future__ import annotations

import asyncio
import signal
import socket
from pathlib import Path
from urllib.parse import urlparse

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
        cert: Path = typer.Option(None, help="application certificate (DER), e.g. from `polewatch certs`"),
        key: Path = typer.Option(None, help="its private key (PEM)"),
    ) -> None:
        """Serve machine state, poles and alarms to OPC UA clients."""
        try:
            from service.opcua.gateway import Gateway
        except ModuleNotFoundError as exc:
            if exc.name != "asyncua":
                raise
            typer.echo(f"polewatch opcua: {missing_extra('asyncua')}", err=True)
            raise typer.Exit(2) from None
        from polewatch.commands.certs import issue_opcua
        from service.store.db import init_db, make_engine, session_factory

        setup_logging(log_level, zenoh=False)
        if (cert is None) != (key is None):
            raise typer.BadParameter("give both --cert and --key, or neither")
        if cert is None:
            own = Path("var/opcua")
            cert, key = own / "opcua.der", own / "opcua-key.pem"
            if not (cert.is_file() and key.is_file()):
                own.mkdir(parents=True, exist_ok=True)
                hosts = [urlparse(endpoint).hostname or "127.0.0.1", "localhost", socket.gethostname()]
                issue_opcua(own, list(dict.fromkeys(hosts)), "urn:polewatch:opcua")
                typer.echo(f"made an OPC UA application certificate {cert}", err=True)
        engine = make_engine(db)
        init_db(engine)  # a gateway started before any worker or API finds the schema there
        gw = Gateway(session_factory(engine), endpoint=endpoint, poll_s=poll, certificate=cert, private_key=key)

        async def main() -> None:
            stop = asyncio.Event()
            loop = asyncio.get_running_loop()
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, stop.set)
            typer.echo(f"OPC UA gateway on {endpoint} (Basic256Sha256 Sign/SignAndEncrypt, API-token users)", err=True)
            await gw.run(stop)

        asyncio.run(main())
