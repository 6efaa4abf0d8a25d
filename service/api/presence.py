"""The API's Zenoh session: which edge agents are alive, and a wake-up when alarms or diagnoses are published.

Agents declare liveliness tokens ``pw/<site>/<machine>/@alive`` (:mod:`schemas.keys`); a token
disappears when its session closes or dies, so the table here follows agents within the Zenoh
liveliness latency (milliseconds on loopback). Zenoh calls back on its own threads; the event loop is
woken with ``call_soon_threadsafe``.
"""
from __future__ import annotations

import asyncio
import logging
import threading
from dataclasses import dataclass
from datetime import UTC, datetime

import zenoh

from schemas import keys
from schemas.bus import open_session

log = logging.getLogger("polewatch.api.presence")

ALIVE_PATTERN = f"{keys.ROOT}/*/*/@alive"


@dataclass
class AgentSeen:
    site: str
    machine: str
    present: bool
    since: datetime  # when it appeared (present) or disappeared (not present), UTC


class Notifier:
    """Wakes every waiting stream when new alarm events may be in the event log."""

    def __init__(self) -> None:
        self._loop: asyncio.AbstractEventLoop | None = None
        self._event: asyncio.Event | None = None

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        self._event = asyncio.Event()

    def _fire(self) -> None:
        if self._event is not None:
            self._event.set()
            self._event = asyncio.Event()

    def notify(self) -> None:
        """Safe from any thread."""
        loop = self._loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(self._fire)

    def snapshot(self) -> asyncio.Event | None:
        """Take before reading the event log, then :meth:`wait` on it: a notify() that lands between
        the read and the wait still wakes the waiter."""
        return self._event

    async def wait(self, timeout: float, event: asyncio.Event | None = None) -> None:
        """Return on the next notify() (after ``event`` was taken) or after ``timeout`` seconds."""
        event = event or self._event
        if event is None:
            await asyncio.sleep(timeout)
            return
        try:
            await asyncio.wait_for(event.wait(), timeout)
        except TimeoutError:
            pass


class Presence:
    def __init__(self, notifier: Notifier) -> None:
        self.notifier = notifier
        self._agents: dict[tuple[str, str], AgentSeen] = {}
        self._lock = threading.Lock()
        self.session: zenoh.Session | None = None
        self._subs: list = []
        self.error: str | None = None

    def start(self, mode: str, listen: list[str], connect: list[str], config_file: str | None = None) -> None:
        try:
            self.session = open_session(mode, listen, connect, config_file)
            self._subs.append(self.session.liveliness().declare_subscriber(ALIVE_PATTERN, self._on_alive, history=True))
            self._subs.append(self.session.declare_subscriber(keys.ALL_ALARMS, self._on_alarm))
            # a diagnoser's pw/<site>/<machine>/diagnosis: the diagnosis streams read the reports now
            self._subs.append(self.session.declare_subscriber(keys.ALL_DIAGNOSES, self._on_alarm))
        except Exception as exc:  # noqa: BLE001 (a bad endpoint must not keep the API down; /healthz says so)
            self.error = f"zenoh session failed: {exc}"
            log.error(self.error)
            self.stop()

    def stop(self) -> None:
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 (cleanup on stop: undeclare the others, close the session)
                pass
        self._subs.clear()
        if self.session is not None:
            self.session.close()
            self.session = None

    @property
    def running(self) -> bool:
        return self.session is not None

    def _on_alive(self, sample: zenoh.Sample) -> None:
        try:
            site, machine = keys.parse_alive_key(str(sample.key_expr))
        except ValueError:
            return
        present = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            self._agents[(site, machine)] = AgentSeen(site, machine, present, datetime.now(UTC))

    def _on_alarm(self, sample: zenoh.Sample) -> None:
        self.notifier.notify()

    def publish_alarm_events(self, events) -> None:
        """Put alarm events (``schemas.alarms.AlarmEventOut``) on ``pw/<site>/<machine>/alarms``; best effort:
        the event log in the database is the record, Zenoh only wakes listeners sooner."""
        session = self.session
        if session is None:
            return
        for ev in events:
            try:
                session.put(keys.alarms_key(ev.site, ev.machine), ev.model_dump_json())
            except Exception as exc:  # noqa: BLE001 (best effort: the event log in the database is the record)
                log.warning("publishing alarm event %s failed: %s", ev.id, exc)

    def agents(self) -> list[AgentSeen]:
        with self._lock:
            return sorted(self._agents.values(), key=lambda a: (a.site, a.machine))

    def is_present(self, site: str, machine: str) -> bool:
        with self._lock:
            seen = self._agents.get((site, machine))
            return bool(seen and seen.present)

    def count_present(self) -> int:
        with self._lock:
            return sum(a.present for a in self._agents.values())
