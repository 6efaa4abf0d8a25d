"""Per-point state of a worker: what identification carries (:class:`service.ident.PointCarry`, by
the rule of :mod:`service.ident.frame`) and which seqs this process stored recently (a resend of
one of those is acknowledged again without touching the store)."""
from __future__ import annotations

from dataclasses import dataclass, field

from schemas.wire import WindowHeader
from service.ident.frame import PointCarry, PointKey, point_key

__all__ = ["PointMemory", "RECENT_SEQS"]

RECENT_SEQS = 4096  # per point


@dataclass
class PointMemory:
    carries: dict[PointKey, PointCarry] = field(default_factory=dict)
    recent: dict[PointKey, dict[int, None]] = field(default_factory=dict)   # insertion-ordered seqs
    limit: int = RECENT_SEQS

    def seen_recently(self, header: WindowHeader) -> bool:
        return header.seq in self.recent.get(point_key(header), ())

    def remember(self, header: WindowHeader) -> None:
        seqs = self.recent.setdefault(point_key(header), {})
        seqs[header.seq] = None
        if len(seqs) > self.limit:
            del seqs[next(iter(seqs))]  # dicts keep insertion order: drop the oldest
