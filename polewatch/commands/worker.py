"""`polewatch worker`: identification worker for a slice of the key space."""
from __future__ import annotations

import gc
import logging
import signal
import threading
from pathlib import Path

import typer

from polewatch import options
from polewatch.logs import setup_logging


def _archive_note(on: bool, steady_every: int) -> str:
    if not on:
        return "off"
    return f"transients + 1/{steady_every} steady" if steady_every else "transients only"


def register(app: typer.Typer) -> None:
    @app.command("worker")
    def worker(
        connect: list[str] = options.connect(),
        listen: list[str] = typer.Option([], help="Zenoh endpoints to listen on (peer mode)"),
        mode: str = typer.Option("client", help="Zenoh mode: client (through a router) or peer"),
        zenoh_config: Path = typer.Option(None, help="Zenoh config file of a secured bus (TLS, auth; `polewatch certs`)"),
        db: str = options.db(),
        keys: str = typer.Option("pw/**", help="key expression of the slice to serve, e.g. 'pw/site-a/**'"),
        order: str = typer.Option("2", help="AR order, or 'auto' (MDL over orders, stabilisation check)"),
        harmonics: int = typer.Option(2, help="ARX harmonics of running speed (0 = plain AR)"),
        forgetting: float = typer.Option(0.99, help="RLS forgetting factor lambda per sample"),
        batch_size: int = typer.Option(64, min=1, help="most windows per batch (one transaction)"),
        min_batch: int = typer.Option(16, min=1, help="windows in the first batch after the queue ran empty "
                                      "(then doubling while a backlog lasts)"),
        batch_ms: float = typer.Option(100.0, help="time budget of one batch (ms): caps the batch by the "
                                       "measured cost per window"),
        linger_ms: float = typer.Option(25.0, min=0.0, help="wait up to this long (ms) after a batch's first window "
                                        "for the batch to fill: larger, cheaper transactions for that much latency"),
        stages: int = typer.Option(1, min=1, max=2, help="2: identification of the next batches overlaps the "
                                   "store of the previous ones (two threads); 1: one thread"),
        queue_size: int = typer.Option(4096, min=1, help="windows queued before the subscriber blocks (back-pressure)"),
        path: str = typer.Option("fast", envvar="POLEWATCH_WORKER_PATH",
                                 help="processing path: fast (batched) or legacy (per window)"),
        metrics_port: int = typer.Option(None, min=1, max=65535, help="serve the worker stats as Prometheus "
                                         "metrics on 127.0.0.1:PORT/metrics (default: off)"),
        log_level: str = options.log_level(),
        register: str = typer.Option("known", envvar="POLEWATCH_REGISTER", help="known = store only machines "
                                     "already in the store (`polewatch register`); auto = register new ones from the bus"),
        register_rate: float = typer.Option(5.0, min=0.0, help="new machines/points registered per second at most"),
        register_burst: int = typer.Option(50, min=0, help="new machines/points registered in one burst at most"),
        max_frame_kb: int = typer.Option(4096, min=1, help="largest window frame accepted [KiB]"),
        queue_mb: int = typer.Option(64, min=1, help="frames queued or in process at most [MiB]; then back-pressure"),
        archive: bool = typer.Option(True, "--archive/--no-archive", help="keep the samples of every transient window "
                                     "(and of every N-th steady one) in the store, with the window (issue #16)"),
        archive_steady_every: int = typer.Option(60, min=0, help="archive one steady window in N per point "
                                                 "(by seq, points out of phase; 0: no steady windows)"),
        keep_days: float = typer.Option(None, min=0.0, help="prune archived samples older than this many days "
                                        "(periodically, in a thread beside the worker; default: keep)"),
        archive_max_mb: float = typer.Option(None, min=0.0, help="prune the oldest archived samples beyond this many "
                                             "MB compressed (periodically; default: no cap)"),
        prune_every_s: float = typer.Option(600.0, min=1.0, help="seconds between two prune rounds"),
    ) -> None:
        """Subscribe to windows, estimate poles, store them, evaluate alarms, publish."""
        from schemas.bus import open_session
        from service.ident import IdentConfig
        from service.ingest.admission import Admission, AdmissionConfig
        from service.ingest.known import known_loader
        from service.store.db import init_db, make_engine, session_factory
        from service.worker import PATHS, Worker, worker_path
        from service.worker.archive import ArchivePolicy, Archiver, Pruner
        from service.worker.metrics import serve_metrics

        if not batch_ms > 0:
            raise typer.BadParameter(f"--batch-ms must be > 0, not {batch_ms}")
        if path not in PATHS:
            raise typer.BadParameter(f"--path must be one of {', '.join(PATHS)}, not {path!r}")
        if order != "auto" and not order.isdigit():
            raise typer.BadParameter(f"--order must be a whole number or 'auto', not {order!r}")
        try:
            admission_config = AdmissionConfig(register=register, register_rate=register_rate, register_burst=register_burst,
                                               max_frame_bytes=max_frame_kb * 1024, queue_bytes=queue_mb * 1024 * 1024)
        except ValueError as exc:
            raise typer.BadParameter(str(exc)) from None
        ident = IdentConfig(order="auto" if order == "auto" else int(order), harmonics=harmonics, forgetting=forgetting)
        setup_logging(log_level)
        engine = make_engine(db)
        init_db(engine)
        zs = open_session(mode, listen, connect, zenoh_config)
        stop = threading.Event()
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        signal.signal(signal.SIGINT, lambda *_: stop.set())
        admission = Admission(admission_config, known_loader(session_factory(engine)))
        archiver = Archiver(ArchivePolicy(archive_steady_every)) if archive else None
        w = Worker(zs, keys_expr=keys, ident=ident, queue_size=queue_size,
                   batch_size=batch_size, min_batch=min_batch, batch_time_s=batch_ms / 1e3, stages=stages,
                   linger_s=linger_ms / 1e3,
                   admission=admission,
                   **worker_path(path, session_factory(engine), archiver or False)).start()
        pruner = None
        if keep_days is not None or archive_max_mb is not None:
            pruner = Pruner(session_factory(engine), keep_days,
                            None if archive_max_mb is None else int(archive_max_mb * 1e6), prune_every_s).start()
        metrics = serve_metrics(w.stats, metrics_port) if metrics_port else None
        # what start-up allocated (modules, compiled kernels, cached statements) lives as long as
        # the process: keep it out of the collector's full passes, which stall whole batches
        gc.collect()
        gc.freeze()
        typer.echo(f"worker serving {keys} -> {db} (batch {min_batch}..{batch_size}, linger {linger_ms:g} ms, "
                   f"budget {batch_ms:g} ms, "
                   f"{path} path{f', metrics on 127.0.0.1:{metrics_port}' if metrics else ''}, register {register}, "
                   f"archive {_archive_note(archive, archive_steady_every)})", err=True)
        try:
            while not stop.wait(5.0):
                logging.getLogger("polewatch.worker").info("stats %s", w.stats.as_dict())
                logging.getLogger("polewatch.worker").info("admission %s", admission.stats.as_dict())
                if archiver is not None:
                    logging.getLogger("polewatch.worker").info("archive rows written %d", archiver.written)
        finally:
            if pruner is not None:
                pruner.stop()
            w.stop()
            zs.close()
            if metrics is not None:
                metrics.shutdown()
