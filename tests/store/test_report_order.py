"""Diagnosis report ids become visible in commit order (migration 0010), so the diagnosis streams,
which poll ``reports_after(cursor)``, deliver every report exactly once even with a pool of diagnosers.

PostgreSQL only (SQLite serialises writers on its database lock). A writer that must block is
detected as blocked by asking the server (pg_stat_activity), not by sleeping.
"""
from __future__ import annotations

import threading

import pytest
from sqlalchemy import text

from service.store import models as m
from service.store.db import init_db, make_engine, session_factory
from service.store.partitions import forget_partitions
from service.store.runs import reports_after
from tests.helpers.diagnoses import T0, seed_report, seed_run
from tests.helpers.wait import wait_until

pytestmark = pytest.mark.postgres


@pytest.fixture
def pg_engine(fresh_pg_schema: str):
    forget_partitions()
    eng = make_engine(fresh_pg_schema)
    init_db(eng)
    yield eng
    eng.dispose()


def _lock_waiting(engine, pid: int) -> bool:
    with engine.connect() as c:
        return c.execute(text("SELECT wait_event_type = 'Lock' FROM pg_stat_activity WHERE pid = :p"),
                         {"p": pid}).scalar() is True


@pytest.mark.parametrize("commit_order", [True, False], ids=["counter", "plain-sequence"])
def test_lower_report_id_committed_later_is_still_delivered(pg_engine, commit_order: bool) -> None:
    Session = session_factory(pg_engine)
    with Session() as s:
        runs = [seed_run(s, "plant", f"m{k}", "r", t_start_ns=T0).id for k in range(2)]
        s.commit()
    if not commit_order:  # what a plain sequence does: the loss the trigger prevents
        with pg_engine.begin() as c:
            c.execute(text("ALTER TABLE diagnosis_reports DISABLE TRIGGER diagnosis_reports_commit_order"))
    cursor, got = 0, []

    def poll() -> list[int]:
        nonlocal cursor
        with Session() as s:
            ids = [d.id for d in reports_after(s, cursor)]
        got.extend(ids)
        cursor = ids[-1] if ids else cursor
        return ids

    a = Session()  # diagnoser A inserts first (the lower id) and commits last
    id_a = seed_report(a, a.get(m.Run, runs[0]), "preload", 0.4).id
    b_pid: list[int] = []
    b_id: list[int] = []
    b_done = threading.Event()

    def diagnoser_b() -> None:
        with Session() as b:
            b_pid.append(b.execute(text("SELECT pg_backend_pid()")).scalar_one())
            b_id.append(seed_report(b, b.get(m.Run, runs[1]), "none", 0.0).id)
            b.commit()
        b_done.set()

    t = threading.Thread(target=diagnoser_b)
    t.start()
    try:
        assert wait_until(lambda: b_done.is_set() or (b_pid and _lock_waiting(pg_engine, b_pid[0])), 60)
        between = poll()
        if commit_order:
            assert not b_done.is_set() and between == [], "B waits for A's counter lock"
        else:
            assert between == b_id and b_id[0] > id_a  # the reader moved past A's lower id
        a.commit()
    finally:
        a.close()
        t.join(60)
    poll()
    if commit_order:
        assert got == [id_a, b_id[0]] and id_a < b_id[0]
    else:
        assert got == b_id  # A was never delivered
