"""The `polewatch diagnoser` loop: close runs -> queue -> claim -> diagnose -> store, alarm, publish.

One loop thread polls every ``poll_s``: it closes the runs that are over (queueing their jobs),
then claims jobs while a slot of the bounded pool (``pool`` threads) is free. Each slot thread runs
one job (:func:`service.jobs.job.run_job`) while a heartbeat renews its lease every third of
``lease_s``; a process killed mid-job leaves its lease to run out, and any diagnoser (this one
restarted, or another) takes the job again after it. Nothing a run contains can stop the loop: a
job that raises fails (a bad record at once, anything else after bounded retries) with the error
text in ``diagnosis_jobs.error``.
"""
from __future__ import annotations

import logging
import os
import socket
import threading
import uuid
from dataclasses import dataclass, field
from datetime import UTC, datetime

from service.jobs import closing, queue
from service.jobs.alarm import ensure_default_rule
from service.jobs.job import BadRun, run_job
from service.jobs.publish import DiagnosisPublisher

log = logging.getLogger("polewatch.diagnoser")


@dataclass
class DiagnoserConfig:
    pool: int = 1                # jobs diagnosed at once (threads); one per machine at most anyway
    lease_s: float = 60.0        # a job whose process is silent this long is taken again
    poll_s: float = 2.0          # close/claim period when idle
    close_after_s: float = 120.0  # a run with no window for this long is over
    max_attempts: int = queue.MAX_ATTEMPTS
    default_rig: str | None = None  # diagnose machines with no bound model against this rig
    owner: str = field(default_factory=lambda: f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}")

    def __post_init__(self) -> None:
        if self.pool < 1 or not self.lease_s > 0 or not self.poll_s > 0 or not self.close_after_s > 0:
            raise ValueError("diagnoser: pool >= 1, lease_s, poll_s and close_after_s > 0")


@dataclass
class DiagnoserStats:
    closed: int = 0
    queued: int = 0
    done: int = 0
    failed: int = 0
    retried: int = 0
    lost: int = 0
    seconds_last: float | None = None
    causes: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def _now() -> datetime:
    return datetime.now(UTC)


class Diagnoser:
    def __init__(self, session_factory, cfg: DiagnoserConfig | None = None, *, bus=None, loader=None,
                 diagnose_kw: dict | None = None) -> None:
        self.sf = session_factory
        self.cfg = cfg or DiagnoserConfig()
        self.publisher = DiagnosisPublisher(bus)
        self.loader = loader
        self.diagnose_kw = diagnose_kw
        self.stats = DiagnoserStats()
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._slots = threading.BoundedSemaphore(self.cfg.pool)
        self._lock = threading.Lock()
        self._busy = 0
        self._thread: threading.Thread | None = None

    # -- lifecycle
    def start(self) -> Diagnoser:
        with self.sf() as s:
            ensure_default_rule(s)
            s.commit()
        self._thread = threading.Thread(target=self._loop, name="diagnoser", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float | None = 30.0) -> None:
        """Stop claiming; wait up to ``timeout`` s for the jobs in hand (their leases run out otherwise)."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)

    @property
    def busy(self) -> int:
        return self._busy

    # -- the loop
    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self.step()
            except Exception:  # the database may be away for a while: log and poll again
                log.exception("diagnoser loop step failed; retrying in %.1f s", self.cfg.poll_s)
            self._wake.wait(self.cfg.poll_s)
            self._wake.clear()
        # let the jobs in hand finish (each holds a slot)
        for _ in range(self.cfg.pool):
            self._slots.acquire(timeout=60)

    def step(self) -> int:
        """Close runs, then claim as many jobs as there are free slots; jobs started."""
        got = closing.close_runs(self.sf, close_after_s=self.cfg.close_after_s, now=_now(),
                                 default_rig=self.cfg.default_rig)
        self.stats.closed += len(got)
        self.stats.queued += sum(c.queued for c in got)
        started = 0
        while not self._stop.is_set() and self._slots.acquire(blocking=False):
            try:
                c = queue.claim(self.sf, self.cfg.owner, lease_s=self.cfg.lease_s, now=_now(),
                                max_attempts=self.cfg.max_attempts)
            except Exception:
                self._slots.release()
                raise
            if c is None:
                self._slots.release()
                break
            with self._lock:
                self._busy += 1
            threading.Thread(target=self._run, args=(c,), name=f"diagnose-{c.run_id}", daemon=True).start()
            started += 1
        return started

    def _heartbeat(self, c: queue.Claim, done: threading.Event) -> None:
        while not done.wait(self.cfg.lease_s / 3):
            try:
                if not queue.renew(self.sf, c, lease_s=self.cfg.lease_s, now=_now()):
                    log.warning("job %s (run %s): lease lost", c.id, c.run_id)
                    return
            except Exception as exc:  # noqa: BLE001 (try again at the next beat, the lease has margin)
                log.warning("job %s: lease renewal failed: %s", c.id, exc)

    def _run(self, c: queue.Claim) -> None:
        done = threading.Event()
        beat = threading.Thread(target=self._heartbeat, args=(c, done), name=f"lease-{c.id}", daemon=True)
        beat.start()
        try:
            out = run_job(self.sf, c, loader=self.loader, default_rig=self.cfg.default_rig, now=_now,
                          diagnose_kw=self.diagnose_kw)
            if out.state == "lost":
                self.stats.lost += 1
            else:
                self.stats.done += 1
                self.stats.seconds_last = out.seconds
                self.stats.causes[out.cause] = self.stats.causes.get(out.cause, 0) + 1
                log.info("run %s diagnosed: %s (gain %.2f) in %.1f s", c.run_id, out.cause, out.gain, out.seconds)
                if out.message is not None:
                    self.publisher.publish(out.message, out.events)
        except (BadRun, ValueError, LookupError) as exc:  # the run itself: no retry can help
            self._fail(c, f"{type(exc).__name__}: {exc}", retry=False)
        except Exception as exc:  # never let one run take the process down
            log.exception("job %s (run %s) failed", c.id, c.run_id)
            self._fail(c, f"{type(exc).__name__}: {exc}", retry=True)
        finally:
            done.set()
            with self._lock:
                self._busy -= 1
            self._slots.release()
            self._wake.set()  # a slot is free: claim the next job now

    def _fail(self, c: queue.Claim, error: str, *, retry: bool) -> None:
        try:
            state = queue.fail(self.sf, c, error, now=_now(), retry=retry, max_attempts=self.cfg.max_attempts)
        except Exception:  # the lease will run out and the job be taken again
            log.exception("job %s: recording the failure failed", c.id)
            return
        if state == "failed":
            self.stats.failed += 1
        elif state == "queued":
            self.stats.retried += 1
        log.warning("job %s (run %s) %s: %s", c.id, c.run_id, state or "lost", error)
