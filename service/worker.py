"""The worker: subscribe -> identify -> store -> evaluate alarms -> publish.

One worker serves a slice of the key space (``pw/**`` by default, ``pw/site-a/**`` when sharded).
Zenoh hands samples over on its own threads; the subscriber callback only queues the payload, and
a processing thread does the rest (optionally two in series, ``stages=2``: one identifying while
the other stores), so a slow database pushes back on the network (BLOCK) instead of dropping
windows.

Per window:
1. decode the frame; a malformed one is logged and counted, never fatal;
2. identify poles per displacement channel, carrying the RLS state from the previous window of the
   same point when the window follows it in sequence (a replayed or out-of-order window gets a
   fresh state and leaves the carried one alone);
3. store window and poles in one transaction, idempotent by (point, seq);
4. evaluate the alarm rules on new windows;
5. acknowledge the seq to the edge (also for duplicates, so the edge buffer lets them go), publish
   the pole frames and the alarm events.
A window whose transaction fails is not acknowledged: the edge's store-and-forward sends it again.

Throughput (issue #9): the processing thread drains up to ``batch_size`` frames and, on the default
fast path, handles them together: identification stacked across points
(:func:`service.ident.many.identify_many`, in waves of at most one window per point so each point's
state advances exactly as frame after frame), one bulk ingest with cached site/machine/point ids
(:mod:`service.store.ingest`), one batched alarm evaluation with cached rules
(:mod:`service.alarms.cache`), one commit. ``fast=False`` (or POLEWATCH_WORKER_PATH=legacy) runs
the per-window reference path; tests/worker holds the two equal row by row.

Latency (issue #9): a batch's alarms are published when the whole batch has committed, so the
drain is adaptive (:class:`DrainPolicy`). After the queue ran empty the next batch starts small
(``min_batch``) and each batch taken while frames keep waiting doubles, up to ``batch_size``: the
first windows of a burst are identified, stored and alarmed on their own, and a backlog is still
worked off in large, cheap batches. A batch is also capped so that its expected processing time
(the measured cost per window, averaged) stays under ``batch_time_s``. A batch waits up to
``linger_s`` after its first frame to fill: at 1000 machines x 2 channels spread over the second
(bench/cluster.py) 16 frames / 25 ms gave batches of ~20 instead of ~6, and cut the CPU of workers
and PostgreSQL by a third (0.95 instead of 1.44 cores) for ~25 ms more p50 and no worse p99.
"""
from __future__ import annotations

import logging
import os
import queue
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone

import numpy as np

from schemas import keys
from schemas.poles import PoleFrame
from schemas.wire import WindowHeader, WireError, decode_window  # sec-bus #18: AckFrame dropped (admission.ack)
from service.alarms import evaluate as evaluate_alarms
from service.alarms.cache import RuleCache, evaluate_batch
from service.ident import IdentConfig, identify_window
from service.ident.many import identify_many
from service.ingest.admission import Admission  # sec-bus #18
from service.ingest.known import known_loader  # sec-bus #18
from service.store.ingest import PointIds, save_windows_cached
from service.store.repository import save_window

log = logging.getLogger("polewatch.worker")

DISPLACEMENT_UNITS = {"m"}
ANGLE_CHANNEL = "angle"
RECENT_SEQS = 4096  # per point: resends of these are acknowledged without touching the store


@dataclass
class WorkerStats:
    received: int = 0
    malformed: int = 0
    stored: int = 0
    duplicates: int = 0
    poles: int = 0
    alarms: int = 0
    failed: int = 0  # windows whose transaction failed (left unacknowledged)
    batches: int = 0  # batches the processing thread took (received / batches = mean batch size)
    last_error: str | None = None

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class _PointState:
    last_seq: int
    run_id: str | None
    ident_state: object


@dataclass
class DrainPolicy:
    """How many frames the processing thread takes next (slow start after idle, doubling while a
    backlog lasts, capped by a time budget). Plain arithmetic, no clock: the worker tells it what
    it took (:meth:`taken`) and how long that took to process (:meth:`measured`)."""

    batch_size: int = 64       # most frames per batch (one transaction)
    min_batch: int = 4         # first batch after the queue ran empty
    batch_time_s: float = 0.1  # aim: expected processing time of one batch [s]
    _next: int = 0
    _cost_s: float | None = None  # averaged processing time per frame [s]

    def __post_init__(self) -> None:
        if self.batch_size < 1 or self.min_batch < 1:
            raise ValueError(f"batch_size and min_batch must be >= 1, got {self.batch_size}, {self.min_batch}")
        if not self.batch_time_s > 0:
            raise ValueError(f"batch_time_s must be > 0 s, got {self.batch_time_s}")
        self.min_batch = min(self.min_batch, self.batch_size)
        self._next = self.min_batch

    def size(self) -> int:
        """Frames to take for the next batch."""
        n = self._next
        if self._cost_s:
            n = min(n, max(self.min_batch, int(self.batch_time_s / self._cost_s)))
        return n

    def taken(self, frames: int, backlog: bool) -> None:
        """A batch of ``frames`` was taken; ``backlog``: frames were still queued behind it."""
        self._next = min(self.batch_size, 2 * max(frames, 1)) if backlog else self.min_batch

    def measured(self, frames: int, seconds: float) -> None:
        """A batch of ``frames`` took ``seconds`` to process."""
        if frames > 0 and seconds >= 0:
            c = seconds / frames
            self._cost_s = c if self._cost_s is None else 0.8 * self._cost_s + 0.2 * c


def window_key_of(keys_expr: str) -> str:
    """'pw/site-a/**' -> 'pw/site-a/**/win'; a key already ending in /win stays."""
    expr = keys_expr.rstrip("/")
    return expr if expr.endswith("/win") else f"{expr}/win"


@dataclass
class Worker:
    """Run with :meth:`start` / :meth:`stop`; or call :meth:`process` directly with frame bytes."""

    zsession: object  # zenoh.Session
    session_factory: object  # sqlalchemy sessionmaker
    keys_expr: str = keys.ALL_WINDOWS
    ident: IdentConfig = field(default_factory=IdentConfig)
    queue_size: int = 4096
    batch_size: int = 64       # most frames per batch; see DrainPolicy
    min_batch: int = 16        # first batch after idle
    batch_time_s: float = 0.1  # time budget of one batch [s]
    linger_s: float = 0.025    # wait up to this long after a batch's first frame for it to fill [s]
    stages: int = 1            # 1: one processing thread; 2: identification overlaps the store (pipelined)
    # batched path (cached ids and rules, bulk ingest, batched alarms); False: the per-window
    # reference path (window by window save_window + evaluate), selectable for a deployed worker by
    # POLEWATCH_WORKER_PATH=legacy (bench/cluster.py --path legacy measures the two)
    fast: bool = field(default_factory=lambda: os.environ.get("POLEWATCH_WORKER_PATH", "fast") != "legacy")
    stats: WorkerStats = field(default_factory=WorkerStats)
    admission: Admission | None = None  # sec-bus #18: None -> Admission() (register=auto) over this store

    def __post_init__(self) -> None:
        if self.admission is None:  # sec-bus #18
            self.admission = Admission(load_known=known_loader(self.session_factory))  # sec-bus #18
        self._queue: queue.Queue[bytes | None] = queue.Queue(self.queue_size)
        self._points: dict[tuple[str, str, str, int], _PointState] = {}  # sec-bus #18: key + epoch
        self._recent: dict[tuple[str, str, str, int], dict[int, None]] = {}  # stored seqs, per point and epoch (sec-bus #18)
        self._thread: threading.Thread | None = None
        self._subscriber = None
        self._publishers: dict[str, object] = {}
        self._ids = PointIds()      # fast path: site/machine/point ids, kept once committed
        self._rules = RuleCache()   # fast path: enabled rules, re-read when alarm_rules changes
        self.drain = DrainPolicy(self.batch_size, self.min_batch, self.batch_time_s)

    # -- lifecycle -------------------------------------------------------------------------
    def start(self) -> "Worker":
        self._warm_up()
        self._thread = threading.Thread(target=self._run, name="polewatch-worker", daemon=True)
        self._thread.start()
        self._subscriber = self.zsession.declare_subscriber(window_key_of(self.keys_expr), self._on_sample)
        log.info("worker subscribed to %s", window_key_of(self.keys_expr))
        return self

    def _warm_up(self) -> None:
        """Compile the identification kernels before the first window waits on them."""
        rng = np.random.default_rng(0)
        n = 64
        angle = np.mod(np.linspace(0, 8 * np.pi, n), 2 * np.pi) if self.ident.harmonics > 0 else None
        _, state = identify_window(rng.standard_normal((2, n)), 512.0, angle=angle, config=self.ident)
        if self.fast:  # the stacked kernels too, fresh and continuing, so the first batch does not load them
            y = rng.standard_normal((2, n))
            first = identify_many([(y, 512.0, angle, None), (y, 512.0, angle, None)], self.ident)
            identify_many([(y, 512.0, angle, s) for _, s in first], self.ident)

    def stop(self, timeout: float = 10.0) -> None:
        if self._subscriber is not None:
            self._subscriber.undeclare()
            self._subscriber = None
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join(timeout)
            self._thread = None

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """True once every queued frame has been processed."""
        deadline = time.monotonic() + timeout
        # every frame put is marked done by the store stage once stored and published
        while self._queue.unfinished_tasks:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.02)
        return True

    def _on_sample(self, sample) -> None:
        # Zenoh thread: hand over and return; blocking here is the back-pressure we want.
        frame = self.admission.take(sample)  # sec-bus #18: None = refused and counted; may wait for queue bytes
        if frame is not None:  # sec-bus #18
            self._queue.put(frame)

    def _take(self) -> tuple[list[bytes], bool]:
        """The next batch from the queue (blocking for its first frame); (frames, stop seen)."""
        batch = [self._queue.get()]
        n = self.drain.size()
        # drain what has queued up meanwhile (one transaction for many windows), waiting up to
        # linger_s after the first frame for the batch to fill: fewer, larger transactions
        deadline = time.monotonic() + self.linger_s
        while len(batch) < n and batch[-1] is not None:
            try:
                batch.append(self._queue.get_nowait())
            except queue.Empty:
                wait = deadline - time.monotonic()
                if wait <= 0:
                    break
                try:
                    batch.append(self._queue.get(timeout=wait))
                except queue.Empty:
                    break
        frames = [f for f in batch if f is not None]
        self.drain.taken(len(frames), backlog=not self._queue.empty())
        return frames, batch[-1] is None

    def _run(self) -> None:
        """With ``stages=2`` two threads: this one decodes and identifies the next batches while the
        store thread stores, commits and publishes the previous ones (merged into one transaction).
        Batches keep their order; identification state only ever advances in this thread. On the
        2-core bench machine under load the thread hand-over cost more CPU than the overlap saved
        (bench/cluster.py --stages: p99 650 vs 350 ms at 1000 machines), so one thread
        (``stages=1``) is the default; the option is for hosts with cores to spare."""
        if self.stages < 2:
            return self._run_serial()
        handoff: queue.Queue = queue.Queue(maxsize=4)
        store = threading.Thread(target=self._store_stage, args=(handoff,), name="polewatch-worker-store",
                                 daemon=True)
        store.start()
        try:
            while True:
                frames, stop = self._take()
                if frames:
                    handoff.put((frames, *self._prepare_guarded(frames)))
                if stop:
                    return
        finally:
            handoff.put(None)
            store.join()
            self._queue.task_done()  # the stop sentinel

    def _store_stage(self, handoff: queue.Queue) -> None:
        carry = None  # a prepared batch that did not fit the previous store round
        while True:
            jobs = [carry if carry is not None else handoff.get()]
            carry = None
            size = len(jobs[0][0]) if jobs[0] is not None else 0
            # what the identification stage prepared meanwhile goes into the same transaction:
            # one store round per group of prepared batches, at most batch_size frames
            while jobs[-1] is not None:
                try:
                    job = handoff.get_nowait()
                except queue.Empty:
                    break
                if job is not None and size + len(job[0]) > self.batch_size:
                    carry = job
                    break
                jobs.append(job)
                size += len(job[0]) if job is not None else 0
            stop = jobs[-1] is None
            jobs = [j for j in jobs if j is not None]
            if jobs:
                self._store_jobs(jobs)
            if stop:
                return

    def _store_jobs(self, jobs: list[tuple]) -> None:
        frames = [f for j in jobs for f in j[0]]
        ready = [j[1] for j in jobs if j[1] is not None]
        t = time.perf_counter()
        self.stats.batches += 1
        try:
            if ready:
                self._finish(([d for p in ready for d in p[0]], [h for p in ready for h in p[1]]))
        except Exception as exc:  # the last line of defence: a batch never stops the worker
            self._batch_failed(frames, exc)
        finally:
            self.drain.measured(len(frames), sum(j[2] for j in jobs) + time.perf_counter() - t)
            self.admission.release(frames)  # sec-bus #18: their bytes leave the budget
            for _ in frames:
                self._queue.task_done()

    def _run_serial(self) -> None:
        while True:
            frames, stop = self._take()
            if frames:
                self._store_jobs([(frames, *self._prepare_guarded(frames))])
            if stop:
                self._queue.task_done()  # the stop sentinel
                return

    def _prepare_guarded(self, frames: list[bytes]) -> tuple[object | None, float]:
        """(prepared batch or None when it failed, seconds spent)."""
        t = time.perf_counter()
        try:
            prepared = self._prepare(frames)
        except Exception as exc:  # the last line of defence: a batch never stops the worker
            prepared = None
            self._batch_failed(frames, exc)
        return prepared, time.perf_counter() - t

    def _batch_failed(self, frames: list[bytes], exc: Exception) -> None:
        self.stats.failed += len(frames)
        self.stats.last_error = f"{type(exc).__name__}: {exc}"
        log.error("window batch processing failed", exc_info=exc)

    # -- one window ------------------------------------------------------------------------
    def process(self, frame: bytes) -> bool | None:
        """Process one frame; True new, False duplicate, None malformed or failed."""
        return self.process_batch([frame])[0]

    def process_batch(self, frames: list[bytes]) -> list[bool | None]:
        """Process frames in one transaction; per frame True new, False duplicate, None dropped.

        If the transaction fails, each frame is tried in a transaction of its own, so one window
        the store refuses cannot hold back the others.
        """
        return self._finish(self._prepare(frames))

    def _prepare(self, frames: list[bytes]) -> tuple[list, list[WindowHeader]]:
        """Decode and identify (the CPU part; runs ahead of the store on the pipelined worker).
        Returns per frame the (header, pole frames) to store, None (malformed) or False (a
        resend of a window this process stored), and the headers of those resends."""
        decoded: list[tuple[WindowHeader, list[PoleFrame]] | bool | None] = []  # None malformed, False resend
        resent: list[WindowHeader] = []
        for frame in frames:
            self.stats.received += 1
            try:
                header, samples = decode_window(frame)
            except WireError as exc:
                self.stats.malformed += 1
                self.stats.last_error = f"malformed window: {exc}"
                log.warning("dropped malformed window frame: %s", exc)
                decoded.append(None)
                continue
            header, problem = self.admission.check(header, samples)  # sec-bus #18: fs, sizes, NaN flag, digest
            if problem is not None:  # sec-bus #18: dropped alone, counted in admission.stats.invalid
                decoded.append(None)  # sec-bus #18
                continue  # sec-bus #18
            if self._seen_recently(header):
                resent.append(header)  # acknowledged again in _finish; the work is skipped
                decoded.append(False)
                continue
            decoded.append((header, samples))
        todo = [i for i, d in enumerate(decoded) if isinstance(d, tuple)]
        if self.fast:
            frames_of = self._identify_many([decoded[i] for i in todo])
        else:
            frames_of = [self._identify(*decoded[i]) for i in todo]
        for i, pole_frames in zip(todo, frames_of):
            decoded[i] = (decoded[i][0], pole_frames)
        return decoded, resent

    def _finish(self, prepared: tuple[list, list[WindowHeader]]) -> list[bool | None]:
        """Store, evaluate alarms, commit, publish (the database part)."""
        decoded, resent = prepared
        for header in resent:
            self.stats.duplicates += 1
            self._publish(header, [], [])
        items = [d for d in decoded if isinstance(d, tuple)]
        try:
            results = self._store(items)
        except Exception as exc:
            if len(items) == 1:
                header = items[0][0]
                self.stats.failed += 1
                self.stats.last_error = f"store failed for {header.point} seq {header.seq}: {exc}"
                log.error("%s (left unacknowledged for replay)", self.stats.last_error)
                results = [None]
            else:
                results = []
                for item in items:
                    try:
                        results.extend(self._store([item]))
                    except Exception as exc1:
                        self.stats.failed += 1
                        self.stats.last_error = f"store failed for {item[0].point} seq {item[0].seq}: {exc1}"
                        log.error("%s (left unacknowledged for replay)", self.stats.last_error)
                        results.append(None)
        for (header, pole_frames), (new, events) in zip(items, (r or (None, []) for r in results)):
            if new is None:
                continue
            self._remember(header)
            if new:
                self.stats.stored += 1
                self.stats.poles += sum(len(f.poles) for f in pole_frames)
                self.stats.alarms += len(events)
            else:
                self.stats.duplicates += 1
            self._publish(header, pole_frames if new else [], events)
        it = iter(r[0] if r else None for r in results)
        return [next(it) if isinstance(d, tuple) else d for d in decoded]

    def _store(self, items: list[tuple[WindowHeader, list[PoleFrame]]]) -> list[tuple[bool, list]]:
        """Store and evaluate alarms for ``items`` in one transaction; (new, events) per item."""
        if not items:
            return []
        if self.fast:
            try:
                return self._store_fast(items)
            except Exception:
                # the cached ids or rules may be what failed (a machine deleted under us): the
                # per-frame retry starts from the store again
                self._ids.clear()
                self._rules.invalidate()
                raise
        out = []
        with self.session_factory() as session:
            now = datetime.now(timezone.utc)
            for header, pole_frames in items:
                new = save_window(session, header, pole_frames)
                events = evaluate_alarms(session, pole_frames, now=now) if new else []
                out.append((new, events))
            session.commit()
        return out

    def _store_fast(self, items: list[tuple[WindowHeader, list[PoleFrame]]]) -> list[tuple[bool, list]]:
        """:meth:`_store` in a few statements per batch: bulk ingest with cached ids, then the
        alarm rules of all new windows at once (cached rules, alarm rows locked together)."""
        with self.session_factory() as session:
            try:
                now = datetime.now(timezone.utc)
                saved = save_windows_cached(session, items, self._ids)
                new = [(frames, mid, pid) for (_, frames), (is_new, mid, pid) in zip(items, saved) if is_new]
                events = iter(evaluate_batch(session, new, now=now, rules=self._rules))
                out = [(is_new, next(events) if is_new else []) for is_new, _, _ in saved]
                session.commit()
            except Exception:
                self._ids.discard()
                raise
        self._ids.commit()
        return out

    def _seen_recently(self, header: WindowHeader) -> bool:
        return header.seq in self._recent.get((header.site, header.machine, header.point, header.epoch), ())  # sec-bus #18: + epoch

    def _remember(self, header: WindowHeader) -> None:
        seqs = self._recent.setdefault((header.site, header.machine, header.point, header.epoch), {})  # sec-bus #18: + epoch
        seqs[header.seq] = None
        if len(seqs) > RECENT_SEQS:
            del seqs[next(iter(seqs))]  # dicts keep insertion order: drop the oldest

    def _identify(self, header: WindowHeader, samples: np.ndarray) -> list[PoleFrame]:
        job = self._ident_job(header, samples)
        if not isinstance(job, tuple):
            return job
        y, angle, state = job[:3]
        return self._ident_done(header, job, identify_window(y, header.fs, angle=angle, config=self.ident, state=state))

    def _identify_many(self, jobs: list[tuple[WindowHeader, np.ndarray]]) -> list[list[PoleFrame]]:
        """:meth:`_identify` for a batch: windows of different points identified together
        (:func:`service.ident.many.identify_many`), in waves that hold at most one window per
        point, so a point's second window in the batch starts from the state its first one left
        (the same state decisions, in the same order, as frame after frame)."""
        out: list = [None] * len(jobs)
        waves: dict[int, list[int]] = {}
        last_wave: dict[tuple[str, str, str], int] = {}
        for i, (header, _) in enumerate(jobs):
            key = (header.site, header.machine, header.point)
            w = last_wave[key] = last_wave.get(key, -1) + 1
            waves.setdefault(w, []).append(i)
        for w in sorted(waves):
            calls = []
            for i in waves[w]:
                job = self._ident_job(*jobs[i])
                if isinstance(job, tuple):
                    calls.append((i, job))
                else:
                    out[i] = job
            results = identify_many([(j[0], jobs[i][0].fs, j[1], j[2]) for i, j in calls], self.ident)
            for (i, job), result in zip(calls, results):
                out[i] = self._ident_done(jobs[i][0], job, result)
        return out

    def _ident_job(self, header: WindowHeader, samples: np.ndarray):  # noqa: ANN202
        """(y, angle, state to continue, channels, base fields) for a window to identify, or its
        (empty) pole frames when there is nothing to identify."""
        channels = [i for i, u in enumerate(header.units) if u in DISPLACEMENT_UNITS]
        t1_ns = header.t0_ns + int(round(header.n / header.fs * 1e9))
        base = dict(
            site=header.site, machine=header.machine, point=header.point, seq=header.seq,
            t0_ns=header.t0_ns, t1_ns=t1_ns, speed_rpm=header.speed_rpm, state=header.state,
            quality=header.quality,
        )
        if not channels or not header.ok:
            return [PoleFrame(channel=header.channels[i], order=0, poles=[], **base) for i in channels]
        angle = None
        if ANGLE_CHANNEL in header.channels and self.ident.harmonics > 0:
            angle = samples[header.channels.index(ANGLE_CHANNEL)].astype(np.float64)
        y = samples[channels].astype(np.float64)
        prev = self._points.get((header.site, header.machine, header.point, header.epoch))  # sec-bus #18: + epoch
        in_sequence = prev is not None and header.seq == prev.last_seq + 1
        if in_sequence and self.ident.reset_on_transient and header.run_id != prev.run_id:
            in_sequence = False
        return y, angle, prev.ident_state if in_sequence else None, channels, base

    def _ident_done(self, header: WindowHeader, job: tuple, result: tuple) -> list[PoleFrame]:
        """Keep the new state (only a window past the last one continues the point) and build the frames."""
        channels, base = job[3], job[4]
        estimates, state = result
        point = (header.site, header.machine, header.point, header.epoch)  # sec-bus #18: + epoch
        prev = self._points.get(point)
        if prev is None or header.seq > prev.last_seq:
            self._points[point] = _PointState(header.seq, header.run_id, state)
        return [
            PoleFrame(channel=header.channels[i], order=est.order, poles=est.poles if est.ok else [], **base)
            for i, est in zip(channels, estimates)
        ]

    def _publisher(self, key: str):
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.zsession.declare_publisher(key)
        return pub

    def _publish(self, header: WindowHeader, frames: list[PoleFrame], events: list) -> None:
        try:
            ack = self.admission.ack(header)  # sec-bus #18: names epoch, seq and the window digest
            self._publisher(keys.ack_key(header.site, header.machine, header.point)).put(ack.model_dump_json())
            for f in frames:
                self._publisher(keys.poles_key(f.site, f.machine, f.point)).put(f.model_dump_json())
            for ev in events:
                self._publisher(keys.alarms_key(header.site, header.machine)).put(ev.model_dump_json())
        except Exception as exc:  # publishing is best effort; the store already has the data
            log.warning("publish after store failed: %s", exc)
