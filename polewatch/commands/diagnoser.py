"""`polewatch diagnoser`: the diagnosis service process (issue #16)."""
from __future__ import annotations

import logging
import signal
import threading
from pathlib import Path

import typer

from polewatch import options
from polewatch.logs import setup_logging
from polewatch.priority import lower_priority


def register(app: typer.Typer) -> None:
    @app.command("diagnoser")
    def diagnoser(
        db: str = options.db(),
        connect: list[str] = options.connect(),
        mode: str = typer.Option("client", help="Zenoh mode: client (through a router) or peer"),
        listen: list[str] = typer.Option([], help="Zenoh endpoints to listen on (peer mode)"),
        zenoh_config: Path = typer.Option(None, help="Zenoh config file of a secured bus"),
        no_zenoh: bool = typer.Option(False, "--no-zenoh", help="publish nothing (store and alarms only)"),
        pool: int = typer.Option(1, min=1, max=64, help="runs diagnosed at once (one per machine at most)"),
        lease_s: float = typer.Option(60.0, min=1.0, help="a job whose process is silent this long [s] is taken again"),
        poll_s: float = typer.Option(2.0, min=0.05, help="how often to look for finished runs and queued jobs [s]"),
        close_after_s: float = typer.Option(120.0, min=1.0, help="a run with no new window for this long [s] is over"),
        max_attempts: int = typer.Option(3, min=1, help="attempts of a job before it is failed"),
        default_rig: str = typer.Option(None, help="diagnose machines with no bound model against this rig "
                                        "(default: only machines with a model, PUT /api/v1/machines/{id}/model)"),
        nice: int = typer.Option(10, min=0, max=19, help="lower this process' CPU priority by this much (Unix "
                                 "nice; 0: unchanged; 19: also SCHED_IDLE; in a session of its own also its "
                                 "autogroup): a diagnosis is advisory batch work that takes a core for seconds "
                                 "and must not delay the workers' window-to-alarm path (polewatch.priority)"),
        log_level: str = options.log_level(),
    ) -> None:
        """Close finished runs, queue one diagnosis per run, diagnose them against each machine's model
        (the code of `polewatch diagnose --measured`), store the reports, raise the `diagnosis`
        advisory, publish on pw/<site>/<machine>/diagnosis."""
        from service.jobs.runner import Diagnoser, DiagnoserConfig
        from service.store.db import init_db, make_engine, session_factory

        setup_logging(log_level)
        # before any thread starts (Zenoh's, the pool's): they inherit the policy
        lowered = lower_priority(nice)
        try:
            cfg = DiagnoserConfig(pool=pool, lease_s=lease_s, poll_s=poll_s, close_after_s=close_after_s,
                                  max_attempts=max_attempts, default_rig=default_rig)
        except ValueError as exc:
            raise typer.BadParameter(str(exc)) from None
        engine = make_engine(db)
        init_db(engine)
        zs = None
        if not no_zenoh:
            from schemas.bus import open_session

            zs = open_session(mode, listen, connect, zenoh_config)
        stop = threading.Event()
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        signal.signal(signal.SIGINT, lambda *_: stop.set())
        d = Diagnoser(session_factory(engine), cfg, bus=zs).start()
        typer.echo(f"diagnoser {cfg.owner}: {db}, pool {pool}, lease {lease_s:g} s, poll {poll_s:g} s, "
                   f"priority: {', '.join(lowered) or 'unchanged'}",
                   err=True)
        try:
            while not stop.wait(10.0):
                logging.getLogger("polewatch.diagnoser").info("stats %s", d.stats.as_dict())
        finally:
            d.stop()
            if zs is not None:
                zs.close()
            engine.dispose()
