"""What the worker publishes after a commit: the ack to the edge, the pole frames, the alarm events.

Publishing is best effort: the store already has the data, and the edge resends what was not
acknowledged."""
from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Any, Protocol

from schemas import keys
from schemas.alarms import AlarmEventOut
from schemas.poles import PoleFrame
from schemas.wire import AckFrame, WindowHeader

__all__ = ["Publishers", "Bus", "plain_ack"]

log = logging.getLogger("polewatch.worker")


class Bus(Protocol):
    """The part of a ``zenoh.Session`` the worker uses."""

    def declare_publisher(self, key: str) -> Any: ...

    def declare_subscriber(self, key: str, handler: Any) -> Any: ...


def plain_ack(header: WindowHeader) -> AckFrame:
    """An ack naming the point, epoch and seq (no digest: for callers without admission)."""
    return AckFrame(point=header.point, epoch=header.epoch, seqs=[header.seq])


class Publishers:
    """One declared publisher per key, reused. ``ack_of`` builds the ack of a stored window
    (:meth:`service.ingest.admission.Admission.ack`: epoch, seq and the window's digest)."""

    def __init__(self, bus: Bus, ack_of: Callable[[WindowHeader], AckFrame] = plain_ack) -> None:
        self._bus = bus
        self._ack_of = ack_of
        self._pubs: dict[str, Any] = {}

    def _publisher(self, key: str) -> Any:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self._bus.declare_publisher(key)
        return pub

    def publish(self, header: WindowHeader, frames: Sequence[PoleFrame], events: Sequence[AlarmEventOut]) -> None:
        try:
            ack = self._ack_of(header)
            self._publisher(keys.ack_key(header.site, header.machine, header.point)).put(ack.model_dump_json())
            for f in frames:
                self._publisher(keys.poles_key(f.site, f.machine, f.point)).put(f.model_dump_json())
            for ev in events:
                self._publisher(keys.alarms_key(header.site, header.machine)).put(ev.model_dump_json())
        except Exception as exc:  # noqa: BLE001 (publishing is best effort; the store already has the data)
            log.warning("publish after store failed: %s", exc)
