"""After an action wrote alarm events: wake this process's streams and tell the bus."""
from __future__ import annotations

from collections.abc import Sequence

from starlette.requests import HTTPConnection

from schemas.alarms import AlarmEventOut


def announce(conn: HTTPConnection, events: Sequence[AlarmEventOut]) -> None:
    """Call after the transaction that wrote ``events`` committed."""
    if not events:
        return
    conn.app.state.notifier.notify()
    presence = conn.app.state.presence
    if presence is not None:
        presence.publish_alarm_events(events)
