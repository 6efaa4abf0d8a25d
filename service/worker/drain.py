"""How many frames the worker's processing thread takes next: :class:`DrainPolicy`.

After the queue ran empty the next batch starts small (``min_batch``) and each batch taken while
frames keep waiting doubles, up to ``batch_size``: the first windows of a burst are identified,
stored and alarmed on their own, and a backlog is still worked off in large, cheap batches. A batch
is also capped so that its expected processing time (the measured cost per frame, averaged) stays
under ``batch_time_s``. Plain arithmetic, no clock: the runner says what it took (:meth:`taken`)
and how long that took to process (:meth:`measured`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["DrainPolicy"]


@dataclass
class DrainPolicy:
    batch_size: int = 64       # most frames per batch (one transaction)
    min_batch: int = 4         # first batch after the queue ran empty
    batch_time_s: float = 0.1  # aim: expected processing time of one batch [s]
    _next: int = field(default=0, init=False, repr=False)
    _cost_s: float | None = field(default=None, init=False, repr=False)  # averaged time per frame [s]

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
