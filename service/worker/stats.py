"""The worker's counters (logged every few seconds, exported by :mod:`service.worker.metrics`)."""
from __future__ import annotations

from dataclasses import asdict, dataclass

__all__ = ["WorkerStats"]


@dataclass
class WorkerStats:
    received: int = 0
    malformed: int = 0
    stored: int = 0
    duplicates: int = 0
    poles: int = 0
    alarms: int = 0
    failed: int = 0    # windows whose transaction failed (left unacknowledged)
    batches: int = 0   # batches the processing thread took (received / batches = mean batch size)
    last_error: str | None = None

    def as_dict(self) -> dict:
        return asdict(self)
