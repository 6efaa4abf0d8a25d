"""Alarm event ids become visible in commit order (migration 0003), so a reader polling
``id > cursor`` through ``service.alarms.store.list_events`` delivers every event exactly once.

PostgreSQL only: SQLite serialises writers on its database lock, so the race cannot happen there.
Writers run in threads on their own connections; nothing here waits on the clock: a writer that
must block is detected as blocked by asking the server (pg_stat_activity), not by sleeping.
"""
from __future__ import annotations

import random
import threading
import time
from datetime import UTC, datetime

import pytest
from sqlalchemy import text

from schemas.alarms import AlarmState
from service.alarms import store as st
from service.alarms.lifecycle import Audit
from service.store import models as m
from service.store import repository as repo
from service.store.db import init_db, make_engine, session_factory
from service.store.partitions import forget_partitions

pytestmark = pytest.mark.postgres
NOW = datetime(2027, 1, 15, 9, 0, tzinfo=UTC)
S = AlarmState


@pytest.fixture
def pg_engine(fresh_pg_schema: str):
    forget_partitions()
    eng = make_engine(fresh_pg_schema)
    init_db(eng)
    yield eng
    eng.dispose()


def _alarm(Session) -> int:
    """One machine, point, rule and alarm row to hang events on."""
    with Session() as s:
        _, machine_id, point_id = repo.ensure_point(s, "s1", "m1", "p1")
        rule = m.AlarmRule(machine_id=machine_id, name="r", kind="damping_floor", spec={}, created_at=NOW,
                           updated_at=NOW)
        s.add(rule)
        s.flush()
        row = st.get_or_create_alarm(s, rule.id, machine_id, point_id, "x", NOW)
        s.commit()
        return row.id


def _write_event(s, alarm_id: int, comment: str) -> int:
    """One audit row through the production writer (record_audit); its id. Does not commit."""
    row = s.get(m.Alarm, alarm_id)
    (ev,) = st.record_audit(s, row, [Audit("ack", S.unack, S.ack, 1, NOW, user="op", comment=comment)])
    return ev.id


def _backend_pid(s) -> int:
    return s.execute(text("SELECT pg_backend_pid()")).scalar_one()


def _wait_until(cond, what: str, limit_s: float = 60.0) -> None:
    """Poll ``cond`` (a server-side fact) until true; the limit only turns a hang into a failure."""
    end = time.monotonic() + limit_s
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"gave up waiting for {what}")
        time.sleep(0.01)


def _lock_waiting(engine, pid: int) -> bool:
    with engine.connect() as c:
        return c.execute(text("SELECT wait_event_type = 'Lock' FROM pg_stat_activity WHERE pid = :p"),
                         {"p": pid}).scalar() is True


class Reader:
    """An event-stream consumer: polls list_events(after_id=cursor) and remembers what it got."""

    def __init__(self, Session) -> None:
        self.Session, self.cursor, self.got = Session, 0, []

    def poll(self) -> list[int]:
        with self.Session() as s:
            evs = st.list_events(s, after_id=self.cursor)
        ids = [e.id for e in evs]
        self.got += ids
        if ids:
            self.cursor = ids[-1]
        return ids


@pytest.mark.parametrize("commit_order", [True, False], ids=["counter", "plain-sequence"])
def test_lower_id_committed_later_is_still_delivered(pg_engine, commit_order: bool) -> None:
    Session = session_factory(pg_engine)
    alarm_id = _alarm(Session)
    if not commit_order:  # the old behaviour: ids straight from the column's sequence
        with pg_engine.begin() as c:
            c.execute(text("ALTER TABLE alarm_events DISABLE TRIGGER alarm_events_commit_order"))
    reader = Reader(Session)

    a = Session()  # writer A: inserts first, so it holds the lower id, and commits last
    id_a = _write_event(a, alarm_id, "A")
    b_pid: list[int] = []
    b_id: list[int] = []
    b_done = threading.Event()

    def writer_b() -> None:
        with Session() as b:
            b_pid.append(_backend_pid(b))
            b_id.append(_write_event(b, alarm_id, "B"))
            b.commit()
        b_done.set()

    t = threading.Thread(target=writer_b)
    t.start()
    try:
        # B either commits (plain sequence) or blocks on the counter row held by A (commit order)
        _wait_until(lambda: b_done.is_set() or (b_pid and _lock_waiting(pg_engine, b_pid[0])), "writer B")
        seen_between = reader.poll()
        if commit_order:
            assert not b_done.is_set(), "B must wait for A's counter lock"
            assert seen_between == []
        else:
            assert seen_between == [b_id[0]] and b_id[0] > id_a  # the reader moved past A's lower id
        a.commit()
    finally:
        a.close()
        t.join(60)
    assert b_done.is_set()
    reader.poll()
    with Session() as s:
        final = [e.id for e in st.list_events(s)]
    assert len(final) == 2
    if commit_order:
        assert final == [id_a, b_id[0]] and id_a < b_id[0]
        assert reader.got == final  # every event, once, in order
    else:
        assert reader.got == [b_id[0]]  # A's event was never delivered: the bug the counter fixes


def test_visible_ids_are_always_a_prefix_of_the_final_order(pg_engine) -> None:
    """Several writers with random hold times (1-3 events per transaction, some rolled back) and a
    reader polling throughout: every snapshot the reader takes holds exactly the ids up to its
    largest one, and the reader ends with every committed event exactly once."""
    Session = session_factory(pg_engine)
    alarm_id = _alarm(Session)
    reader = Reader(Session)
    stop = threading.Event()
    snapshots: list[list[int]] = []
    errors: list[BaseException] = []

    def writer(k: int) -> None:
        rnd = random.Random(k)
        try:
            for j in range(8):
                with Session() as s:
                    for i in range(rnd.randint(1, 3)):
                        _write_event(s, alarm_id, f"{k}.{j}.{i}")
                    time.sleep(rnd.uniform(0, 0.01))  # hold the transaction open a little
                    if rnd.random() < 0.2:
                        s.rollback()
                    else:
                        s.commit()
        except BaseException as exc:  # noqa: BLE001 (re-raised in the test thread)
            errors.append(exc)

    def snap() -> None:
        while not stop.is_set():
            with Session() as s:
                snapshots.append([e.id for e in st.list_events(s, limit=10_000)])
            reader.poll()

    threads = [threading.Thread(target=writer, args=(k,)) for k in range(4)]
    watcher = threading.Thread(target=snap)
    watcher.start()
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    stop.set()
    watcher.join(60)
    assert not errors, errors
    reader.poll()
    with Session() as s:
        final = [e.id for e in st.list_events(s, limit=10_000)]
    assert final == sorted(final) and len(final) > 0
    for ids in snapshots:
        assert ids == [i for i in final if i <= (ids[-1] if ids else 0)]
    assert reader.got == final
