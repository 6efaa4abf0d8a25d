"""The worker: subscribe -> queue -> drain in batches -> :class:`~service.worker.pipeline.Pipeline`.

One worker serves a slice of the key space (``pw/**`` by default, ``pw/site-a/**`` when sharded).
Zenoh hands samples over on its own threads; the subscriber callback only queues the payload, and
a processing thread does the rest (optionally two in series, ``stages=2``: one identifying while
the other stores), so a slow database pushes back on the network (BLOCK) instead of dropping
windows.

Latency (issue #9): a batch's alarms are published when the whole batch has committed, so the
drain is adaptive (:class:`~service.worker.drain.DrainPolicy`), and a batch waits up to
``linger_s`` after its first frame to fill: at 1000 machines x 2 channels spread over the second
(bench/cluster.py) 16 frames / 25 ms gave batches of ~20 instead of ~6, and cut the CPU of workers
and PostgreSQL by a third (0.95 instead of 1.44 cores) for ~25 ms more p50 and no worse p99.
"""
from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from schemas import keys
from service.ident import IdentConfig
from service.ident.frame import identify_frames
from service.ingest.admission import Admission
from service.ingest.known import known_loader
from service.worker.drain import DrainPolicy
from service.worker.pipeline import Outcome, Pipeline, Prepared
from service.worker.publish import Bus, Publishers
from service.worker.sinks import BatchIdentifier, Sink
from service.worker.stats import WorkerStats

__all__ = ["Worker", "Job", "window_key_of"]

log = logging.getLogger("polewatch.worker")


def window_key_of(keys_expr: str) -> str:
    """'pw/site-a/**' -> 'pw/site-a/**/win'; a key already ending in /win stays."""
    expr = keys_expr.rstrip("/")
    return expr if expr.endswith("/win") else f"{expr}/win"


class Job(NamedTuple):
    """A taken batch after identification: its frames, the prepared batch (None when preparing
    failed) and the seconds preparing took."""

    frames: list[bytes]
    prepared: Prepared | None
    seconds: float


@dataclass
class Worker:
    """Run with :meth:`start` / :meth:`stop`; or call :meth:`process_batch` directly with frame bytes.

    ``sink`` stores (:class:`~service.worker.sinks.BatchedSink` or ``ReferenceSink``), ``identify``
    turns decoded windows into pole frames (:func:`service.ident.identify_frames` by default)."""

    zsession: Bus
    sink: Sink
    keys_expr: str = keys.ALL_WINDOWS
    ident: IdentConfig = field(default_factory=IdentConfig)
    identify: BatchIdentifier = identify_frames
    queue_size: int = 4096
    batch_size: int = 64       # most frames per batch; see DrainPolicy
    min_batch: int = 16        # first batch after idle
    batch_time_s: float = 0.1  # time budget of one batch [s]
    linger_s: float = 0.025    # wait this long after a batch's first frame for it to fill [s]
    stages: int = 1            # 2: identification of the next batches overlaps the store of the previous
    stats: WorkerStats = field(default_factory=WorkerStats)
    # what may enter from the bus (issue #18); None: register auto, machines known from the sink's store
    admission: Admission | None = None

    def __post_init__(self) -> None:
        if self.admission is None:
            sf = getattr(self.sink, "session_factory", None)
            self.admission = Admission(load_known=known_loader(sf) if sf is not None else None)
        self.queue: queue.Queue[bytes | None] = queue.Queue(self.queue_size)
        self.pipeline = Pipeline(self.sink, Publishers(self.zsession, self.admission.ack), self.ident, self.identify,
                                 self.stats, admission=self.admission)
        self.drain = DrainPolicy(self.batch_size, self.min_batch, self.batch_time_s)
        self._thread: threading.Thread | None = None
        self._subscriber: Any = None

    # -- lifecycle -------------------------------------------------------------------------
    def start(self) -> Worker:
        self.pipeline.warm_up()
        self._thread = threading.Thread(target=self.run, name="polewatch-worker", daemon=True)
        self._thread.start()
        self._subscriber = self.zsession.declare_subscriber(window_key_of(self.keys_expr), self._on_sample)
        log.info("worker subscribed to %s", window_key_of(self.keys_expr))
        return self

    def stop(self, timeout: float = 10.0) -> None:
        if self._subscriber is not None:
            self._subscriber.undeclare()
            self._subscriber = None
        if self._thread is not None:
            self.queue.put(None)
            self._thread.join(timeout)
            self._thread = None

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """True once every queued frame has been processed."""
        deadline = time.monotonic() + timeout
        # every frame put is marked done by the store stage once stored and published
        while self.queue.unfinished_tasks:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.02)
        return True

    def _on_sample(self, sample: Any) -> None:
        # Zenoh thread: admit (size, key, header == key, registration, byte budget: may wait, which
        # is the back-pressure we want), then hand over and return.
        assert self.admission is not None
        frame = self.admission.take(sample)  # None: refused and counted in admission.stats
        if frame is not None:
            self.queue.put(frame)

    # -- without threads -------------------------------------------------------------------
    def process(self, frame: bytes) -> Outcome:
        """Process one frame; True new, False duplicate, None malformed or failed."""
        return self.pipeline.process_batch([frame])[0]

    def process_batch(self, frames: Sequence[bytes]) -> list[Outcome]:
        """Process frames in one transaction (see :class:`~service.worker.pipeline.Pipeline`)."""
        return self.pipeline.process_batch(frames)

    # -- the processing thread(s) ----------------------------------------------------------
    def take(self) -> tuple[list[bytes], bool]:
        """The next batch from the queue (blocking for its first frame); (frames, stop seen)."""
        batch = [self.queue.get()]
        n = self.drain.size()
        # drain what has queued up meanwhile (one transaction for many windows), waiting up to
        # linger_s after the first frame for the batch to fill: fewer, larger transactions
        deadline = time.monotonic() + self.linger_s
        while len(batch) < n and batch[-1] is not None:
            try:
                batch.append(self.queue.get_nowait())
            except queue.Empty:
                wait = deadline - time.monotonic()
                if wait <= 0:
                    break
                try:
                    batch.append(self.queue.get(timeout=wait))
                except queue.Empty:
                    break
        frames = [f for f in batch if f is not None]
        self.drain.taken(len(frames), backlog=not self.queue.empty())
        return frames, batch[-1] is None

    def run(self) -> None:
        """The processing loop, until the stop sentinel (None) is taken from the queue.

        With ``stages=2`` two threads: this one decodes and identifies the next batches while the
        store thread stores, commits and publishes the previous ones (merged into one transaction).
        Batches keep their order; identification state only ever advances in this thread. On the
        2-core bench machine under load the thread hand-over cost more CPU than the overlap saved
        (bench/cluster.py --stages: p99 650 vs 350 ms at 1000 machines), so one thread
        (``stages=1``) is the default; the option is for hosts with cores to spare."""
        if self.stages < 2:
            while True:
                frames, stop = self.take()
                if frames:
                    self._store_jobs([self._prepare_guarded(frames)])
                if stop:
                    self.queue.task_done()  # the stop sentinel
                    return
        handoff: queue.Queue[Job | None] = queue.Queue(maxsize=4)
        store = threading.Thread(target=self._store_stage, args=(handoff,), name="polewatch-worker-store",
                                 daemon=True)
        store.start()
        try:
            while True:
                frames, stop = self.take()
                if frames:
                    handoff.put(self._prepare_guarded(frames))
                if stop:
                    return
        finally:
            handoff.put(None)
            store.join()
            self.queue.task_done()  # the stop sentinel

    def _store_stage(self, handoff: queue.Queue[Job | None]) -> None:
        carry: Job | None = None  # a prepared batch that did not fit the previous store round
        while True:
            first = carry if carry is not None else handoff.get()
            carry = None
            if first is None:
                return
            jobs = [first]
            size, stop = len(first.frames), False
            # what the identification stage prepared meanwhile goes into the same transaction:
            # one store round per group of prepared batches, at most batch_size frames
            while True:
                try:
                    job = handoff.get_nowait()
                except queue.Empty:
                    break
                if job is None:
                    stop = True
                    break
                if size + len(job.frames) > self.batch_size:
                    carry = job
                    break
                jobs.append(job)
                size += len(job.frames)
            self._store_jobs(jobs)
            if stop:
                return

    def _prepare_guarded(self, frames: list[bytes]) -> Job:
        t = time.perf_counter()
        try:
            prepared: Prepared | None = self.pipeline.prepare(frames)
        except Exception as exc:  # noqa: BLE001 (the last line of defence: a batch never stops the worker)
            prepared = None
            self.pipeline.batch_failed(frames, exc)
        return Job(frames, prepared, time.perf_counter() - t)

    def _store_jobs(self, jobs: list[Job]) -> None:
        frames = [f for j in jobs for f in j.frames]
        ready = [j.prepared for j in jobs if j.prepared is not None]
        t = time.perf_counter()
        self.stats.batches += 1
        try:
            if ready:
                self.pipeline.finish(Prepared.merge(ready))
        except Exception as exc:  # noqa: BLE001 (the last line of defence: a batch never stops the worker)
            self.pipeline.batch_failed(frames, exc)
        finally:
            self.drain.measured(len(frames), sum(j.seconds for j in jobs) + time.perf_counter() - t)
            assert self.admission is not None
            self.admission.release(frames)  # their bytes leave the budget
            for _ in frames:
                self.queue.task_done()
