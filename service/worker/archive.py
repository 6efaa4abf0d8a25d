"""The worker's hook into the transient archive (issue #16): which new windows keep their samples.

:class:`Archiver` is called by both sinks inside the transaction that stores the windows (so a
stored window of a transient always has its samples, and a failed transaction leaves neither):

* every window of a startup or coastdown, or carrying a run_id, is archived (kind ``transient``);
* any other window one in ``steady_every`` per point (kind ``steady``; 0 = none), by its seq and
  a fixed phase per point (:mod:`service.worker.decimate`): stateless, the same windows after a
  restart or a replay, one in N per point whatever the batching, and not all machines' in the same
  second.

The cost on the hot path is the selection (a few attribute reads per window), and for the archived
windows one SELECT of their ids per batch, the codec (~0.1 ms per 3 x 512 samples) and one INSERT.
"""
from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from schemas.wire import WindowHeader
from service.store.archive import STEADY, TRANSIENT, ArchiveItem, save_samples
from service.store.retention import PruneResult, prune
from service.worker.decimate import kept

__all__ = ["ArchivePolicy", "Archiver", "archiver_of", "Pruner", "DEFAULT_STEADY_EVERY"]

log = logging.getLogger("polewatch.worker")

DEFAULT_STEADY_EVERY = 60  # one steady window a minute at the edge's 1 s windows


@dataclass(frozen=True)
class ArchivePolicy:
    steady_every: int = DEFAULT_STEADY_EVERY  # archive one non-transient window in N per point; 0: never

    def __post_init__(self) -> None:
        if self.steady_every < 0:
            raise ValueError(f"steady_every must be >= 0 (0 = no steady windows), not {self.steady_every}")

    def kind(self, header: WindowHeader) -> str | None:
        """``transient``, ``steady`` or None (not archived) for a window."""
        if header.transient:
            return TRANSIENT
        if kept(header, self.steady_every):
            return STEADY
        return None


class Archiver:
    """Archives the chosen windows of a stored batch (see the module docstring)."""

    def __init__(self, policy: ArchivePolicy | None = None) -> None:
        self.policy = policy or ArchivePolicy()
        self.written = 0  # rows written (counted before the commit: a failed batch is retried)

    def store(self, session: Any, items: Sequence[Any], ids: Sequence[tuple[int, int] | None] | None = None) -> int:
        """Archive what the policy chooses among ``items`` (:class:`service.worker.sinks.Identified`
        of windows new in this transaction, with their samples). ``ids``: per item (machine_id,
        point_id) when the caller knows them, else looked up. Returns the rows written."""
        todo = []
        for i, it in enumerate(items):
            kind = self.policy.kind(it.header)
            if kind is None or it.samples is None:  # no samples: an item built without them (not the pipeline's)
                continue
            mid_pid = ids[i] if ids is not None else None
            todo.append(ArchiveItem(it.header, it.samples, kind, point_id=mid_pid[1] if mid_pid else None,
                                    machine_id=mid_pid[0] if mid_pid else None))
        n = save_samples(session, todo) if todo else 0
        self.written += n
        return n


def archiver_of(archive: Archiver | bool | None) -> Archiver | None:
    """A sink's ``archive`` argument: True (the default policy), False/None (off) or an Archiver."""
    if archive is True:
        return Archiver()
    if archive is False or archive is None:
        return None
    return archive


class Pruner:
    """Periodic retention beside the worker (``polewatch worker --keep-days/--archive-max-mb``): a
    thread of its own running :func:`service.store.retention.prune` every ``every_s`` seconds in
    its own transaction, so the window path never waits on it. A failed round is logged and the
    next one tried; it never stops the worker."""

    def __init__(self, session_factory: Callable[[], Any], keep_days: float | None, max_bytes: int | None,
                 every_s: float = 600.0) -> None:
        if not every_s > 0:
            raise ValueError(f"prune interval must be > 0 s, not {every_s}")
        self.session_factory, self.keep_days, self.max_bytes, self.every_s = session_factory, keep_days, max_bytes, every_s
        self.last: PruneResult | None = None
        self.rounds = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def run_once(self) -> PruneResult:
        with self.session_factory() as s:
            res = prune(s, keep_days=self.keep_days, max_bytes=self.max_bytes)
            s.commit()
        self.last, self.rounds = res, self.rounds + 1
        if res.deleted_rows or not res.cap_met:
            log.info("archive pruned %s", res.as_dict())
        return res

    def _loop(self) -> None:
        while True:
            try:
                self.run_once()
            except Exception:  # retention must never take the worker down: log, try again next round
                log.exception("archive prune failed; trying again in %g s", self.every_s)
            if self._stop.wait(self.every_s):
                return

    def start(self) -> Pruner:
        self._thread = threading.Thread(target=self._loop, name="polewatch-archive-prune", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 10.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
