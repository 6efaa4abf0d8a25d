"""One batch of frames through the worker, without threads: decode -> identify (:meth:`Pipeline.prepare`,
the CPU part) -> store, evaluate alarms, commit, publish (:meth:`Pipeline.finish`, the database part).

Per window:
1. decode the frame; a malformed one is logged and counted, never fatal;
2. a resend of a window this process stored is acknowledged again, nothing else;
3. identify poles per displacement channel (:func:`service.ident.identify_frames`, or the injected
   identifier), carrying the RLS state by the rule of :mod:`service.ident.frame`;
4. store window and poles and evaluate the alarm rules of new windows, in one transaction for the
   batch (the injected :class:`~service.worker.sinks.Sink`), idempotent by (point, seq);
5. acknowledge the seq to the edge (also for duplicates, so the edge buffer lets them go), publish
   the pole frames and the alarm events.
If the batch's transaction fails each window is tried in a transaction of its own, so one window
the store refuses cannot hold back the others; a window whose transaction fails is not
acknowledged: the edge's store-and-forward sends it again.
"""
from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from schemas.wire import WindowHeader, WireError, decode_window
from service.ident import IdentConfig, identify_window
from service.ident.frame import identify_frames
from service.ident.many import identify_many
from service.ingest.admission import Admission
from service.worker.points import PointMemory
from service.worker.publish import Publishers
from service.worker.sinks import BatchIdentifier, Identified, Sink, Stored
from service.worker.stats import WorkerStats

__all__ = ["Pipeline", "Prepared", "Slot", "Outcome"]

log = logging.getLogger("polewatch.worker")

Slot = Identified | Literal[False] | None   # per frame: to store, a resend (False), malformed (None)
Outcome = bool | None                       # per frame: True new, False duplicate, None dropped


@dataclass
class Prepared:
    """A decoded and identified batch: one slot per frame, and the headers of the resends."""

    slots: list[Slot]
    resent: list[WindowHeader]

    @staticmethod
    def merge(batches: Sequence[Prepared]) -> Prepared:
        return Prepared([s for b in batches for s in b.slots], [h for b in batches for h in b.resent])


@dataclass
class Pipeline:
    sink: Sink
    publishers: Publishers
    ident: IdentConfig = field(default_factory=IdentConfig)
    identify: BatchIdentifier = identify_frames
    stats: WorkerStats = field(default_factory=WorkerStats)
    points: PointMemory = field(default_factory=PointMemory)
    # per-frame checks after decoding (fs, sizes, NaN flag) and the digest its ack names (issue #18)
    admission: Admission = field(default_factory=Admission)

    def warm_up(self) -> None:
        """Compile the identification kernels (single and stacked, fresh and continuing) before the
        first window waits on them."""
        rng = np.random.default_rng(0)
        n = 64
        angle = np.mod(np.linspace(0, 8 * np.pi, n), 2 * np.pi) if self.ident.harmonics > 0 else None
        identify_window(rng.standard_normal((2, n)), 512.0, angle=angle, config=self.ident)
        y = rng.standard_normal((2, n))
        first = identify_many([(y, 512.0, angle, None), (y, 512.0, angle, None)], self.ident)
        identify_many([(y, 512.0, angle, s) for _, s in first], self.ident)

    def process_batch(self, frames: Sequence[bytes]) -> list[Outcome]:
        """Frames in one transaction; per frame True new, False duplicate, None dropped."""
        return self.finish(self.prepare(frames))

    def prepare(self, frames: Sequence[bytes]) -> Prepared:
        """Decode and identify (runs ahead of the store on the pipelined worker)."""
        slots: list[Slot] = []
        resent: list[WindowHeader] = []
        todo: list[tuple[int, WindowHeader, np.ndarray]] = []
        for frame in frames:
            self.stats.received += 1
            try:
                header, samples = decode_window(frame)
            except WireError as exc:
                self.stats.malformed += 1
                self.stats.last_error = f"malformed window: {exc}"
                log.warning("dropped malformed window frame: %s", exc)
                slots.append(None)
                continue
            header, problem = self.admission.check(header, samples)
            if problem is not None:  # dropped alone, counted in admission.stats.invalid
                slots.append(None)
                continue
            if self.points.seen_recently(header):
                resent.append(header)  # acknowledged again in finish; the work is skipped
                slots.append(False)
                continue
            todo.append((len(slots), header, samples))
            slots.append(None)  # filled below
        pole_frames = self.identify([(h, s) for _, h, s in todo], self.ident, self.points.carries)
        for (i, header, samples), pf in zip(todo, pole_frames):
            slots[i] = Identified(header, pf, samples)
        return Prepared(slots, resent)

    def finish(self, prepared: Prepared) -> list[Outcome]:
        """Store, evaluate alarms, commit, publish."""
        for header in prepared.resent:
            self.stats.duplicates += 1
            self.publishers.publish(header, [], [])
        items = [s for s in prepared.slots if isinstance(s, Identified)]
        results = self._store(items)
        for item, res in zip(items, results):
            if res is None:
                continue
            self.points.remember(item.header)
            if res.new:
                self.stats.stored += 1
                self.stats.poles += sum(len(f.poles) for f in item.frames)
                self.stats.alarms += len(res.events)
            else:
                self.stats.duplicates += 1
            self.publishers.publish(item.header, item.frames if res.new else [], res.events)
        it = iter(None if r is None else r.new for r in results)
        return [next(it) if isinstance(s, Identified) else s for s in prepared.slots]

    def _store(self, items: list[Identified]) -> list[Stored | None]:
        """The batch in one transaction; when that fails, each item in its own (None: failed)."""
        try:
            return list(self.sink.store(items))
        except Exception as exc:  # noqa: BLE001 (any sink failure: retry item by item, lose only the bad one)
            if len(items) == 1:
                self._store_failed(items[0], exc)
                return [None]
        out: list[Stored | None] = []
        for item in items:
            try:
                out.extend(self.sink.store([item]))
            except Exception as exc1:  # noqa: BLE001 (one bad item never stops the worker)
                self._store_failed(item, exc1)
                out.append(None)
        return out

    def _store_failed(self, item: Identified, exc: Exception) -> None:
        self.stats.failed += 1
        self.stats.last_error = f"store failed for {item.header.point} seq {item.header.seq}: {exc}"
        log.error("%s (left unacknowledged for replay)", self.stats.last_error)

    def batch_failed(self, frames: Sequence[bytes], exc: Exception) -> None:
        """The last line of defence: a batch that raised is counted, logged and dropped."""
        self.stats.failed += len(frames)
        self.stats.last_error = f"{type(exc).__name__}: {exc}"
        log.error("window batch processing failed", exc_info=exc)
