"""Publish a finished diagnosis on Zenoh, ``pw/<site>/<machine>/diagnosis`` (JSON
:class:`schemas.models.DiagnosisMessage`), and its alarm events on ``pw/<site>/<machine>/alarms``.

Best effort, after the commit: the store already has the report and the alarm, a subscriber that
missed the message reads them from the API.
"""
from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

from schemas import keys
from schemas.alarms import AlarmEventOut
from schemas.models import DiagnosisMessage

log = logging.getLogger("polewatch.diagnoser")


class DiagnosisPublisher:
    """One declared Zenoh publisher per key, reused; ``bus`` None publishes nothing."""

    def __init__(self, bus: Any | None) -> None:
        self._bus = bus
        self._pubs: dict[str, Any] = {}

    def _pub(self, key: str) -> Any:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self._bus.declare_publisher(key)
        return pub

    def publish(self, msg: DiagnosisMessage, events: Sequence[AlarmEventOut] = ()) -> None:
        if self._bus is None:
            return
        try:
            self._pub(keys.diagnosis_key(msg.site, msg.machine)).put(msg.model_dump_json())
            for ev in events:
                self._pub(keys.alarms_key(ev.site, ev.machine)).put(ev.model_dump_json())
        except Exception as exc:  # noqa: BLE001 (best effort: the store has it)
            log.warning("publishing the diagnosis of run %s failed: %s", msg.run_id, exc)
