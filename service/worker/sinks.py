"""Where the worker's identified windows go: a :class:`Sink` stores them and evaluates the alarm
rules of the new ones in one transaction.

* :class:`BatchedSink` (the default): a few statements per batch, bulk ingest with cached
  site/machine/point ids (:mod:`service.store.ingest`), then the alarm rules of all new windows at
  once (:mod:`service.alarms.cache`: cached rules, alarm rows locked together);
* :class:`ReferenceSink`: window by window, ``save_window`` and ``evaluate`` (the reference the
  batched one is held equal to, row by row, in tests/worker; bench/worker.py measures the two).

The caller chooses by passing one to :class:`service.worker.Worker`; :func:`worker_path` names the
two pairings of sink and identifier that ``polewatch worker --path`` offers.
"""
from __future__ import annotations

from collections.abc import Callable, MutableMapping, Sequence
from datetime import UTC, datetime
from typing import Any, NamedTuple, Protocol

import numpy as np

from schemas.alarms import AlarmEventOut
from schemas.poles import PoleFrame
from schemas.wire import WindowHeader
from service.alarms import evaluate as evaluate_alarms
from service.alarms.cache import RuleCache, evaluate_batch
from service.ident import IdentConfig
from service.ident.frame import PointCarry, PointKey, identify_each, identify_frames
from service.store.ingest import PointIds, save_windows_cached
from service.store.repository import save_window
from service.store.writes import ensure_point
from service.worker.archive import Archiver, archiver_of
from service.worker.orders import write_orders

__all__ = ["Identified", "Stored", "Sink", "BatchedSink", "ReferenceSink", "BatchIdentifier", "worker_path",
           "PATHS"]

SessionFactory = Callable[[], Any]   # a sqlalchemy sessionmaker
BatchIdentifier = Callable[[Sequence[tuple[WindowHeader, np.ndarray]], IdentConfig,
                            MutableMapping[PointKey, PointCarry]], list[list[PoleFrame]]]


class Identified(NamedTuple):
    """A decoded window and its pole frames, ready to store; ``samples`` the decoded (channels, n)
    float32 block (issue #16: the order vectors and the archive are made from it)."""

    header: WindowHeader
    frames: list[PoleFrame]
    samples: np.ndarray | None = None


class Stored(NamedTuple):
    new: bool                     # False: (point, seq) was already stored
    events: list[AlarmEventOut]   # alarm events of a new window


class Sink(Protocol):
    def store(self, items: Sequence[Identified]) -> list[Stored]:
        """Store ``items`` and evaluate the alarm rules of the new ones in one transaction (all
        or nothing; raises when the transaction fails)."""
        ...


class ReferenceSink:
    """Window by window: ``save_window`` then ``evaluate``, one transaction per call. ``archive``:
    the transient archive's hook (:mod:`service.worker.archive`; True: default policy, False: off)."""

    def __init__(self, session_factory: SessionFactory, archive: Archiver | bool = True) -> None:
        self.session_factory = session_factory
        self.archive = archiver_of(archive)

    def store(self, items: Sequence[Identified]) -> list[Stored]:
        if not items:
            return []
        out = []
        with self.session_factory() as session:
            now = datetime.now(UTC)
            for it in items:
                new = save_window(session, it.header, it.frames)
                if new:  # issue #16: archive and order vectors, same transaction, one id lookup for both
                    h = it.header
                    _, mid, pid = ensure_point(session, h.site, h.machine, h.point)
                    if self.archive is not None:
                        self.archive.store(session, [it], [(mid, pid)])
                    write_orders(session, [(h, it.samples, mid, pid)])
                out.append(Stored(new, evaluate_alarms(session, it.frames, now=now) if new else []))
            session.commit()
        return out


class BatchedSink:
    """A few statements per batch: bulk ingest with cached ids, then the alarm rules of all new
    windows at once with cached rules (see the module docstring); ``archive`` as ReferenceSink's."""

    def __init__(self, session_factory: SessionFactory, archive: Archiver | bool = True) -> None:
        self.session_factory = session_factory
        self.archive = archiver_of(archive)
        self.ids = PointIds()      # site/machine/point ids, kept once committed
        self.rules = RuleCache()   # enabled rules, re-read when alarm_rules changes

    def store(self, items: Sequence[Identified]) -> list[Stored]:
        if not items:
            return []
        try:
            return self._store(items)
        except Exception:
            # the cached ids or rules may be what failed (a machine deleted under us): the
            # per-frame retry starts from the store again
            self.ids.clear()
            self.rules.invalidate()
            raise

    def _store(self, items: Sequence[Identified]) -> list[Stored]:
        with self.session_factory() as session:
            try:
                now = datetime.now(UTC)
                saved = save_windows_cached(session, [(it.header, it.frames) for it in items], self.ids)
                new = [(it.frames, mid, pid) for it, (is_new, mid, pid) in zip(items, saved) if is_new]
                if self.archive is not None:
                    fresh = [(it, (mid, pid)) for it, (is_new, mid, pid) in zip(items, saved) if is_new]
                    self.archive.store(session, [f[0] for f in fresh], [f[1] for f in fresh])
                # issue #16: the new windows' order vectors, same transaction
                write_orders(session, [(it.header, it.samples, mid, pid)
                                       for it, (is_new, mid, pid) in zip(items, saved) if is_new])
                events = iter(evaluate_batch(session, new, now=now, rules=self.rules))
                out = [Stored(is_new, next(events) if is_new else []) for is_new, _, _ in saved]
                session.commit()
            except Exception:
                self.ids.discard()
                raise
        self.ids.commit()
        return out


PATHS = ("fast", "legacy")


def worker_path(name: str, session_factory: SessionFactory, archive: Archiver | bool = True) -> dict[str, Any]:
    """The ``sink`` and ``identify`` arguments of :class:`service.worker.Worker` for a named path:
    ``fast`` (batched sink, identification stacked across points) or ``legacy`` (reference sink,
    window after window); ``archive`` goes to the sink."""
    if name == "fast":
        return {"sink": BatchedSink(session_factory, archive), "identify": identify_frames}
    if name == "legacy":
        return {"sink": ReferenceSink(session_factory, archive), "identify": identify_each}
    raise ValueError(f"worker path must be one of {', '.join(PATHS)}, not {name!r}")
