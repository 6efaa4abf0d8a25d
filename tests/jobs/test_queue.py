"""The diagnosis queue on both databases: idempotent by run, one live job per machine, leases,
reclaim after a lease, bounded retries, a lost lease can neither finish nor fail."""
from __future__ import annotations

import threading
from datetime import UTC, datetime, timedelta

from sqlalchemy import select

from service.jobs import queue
from service.store import models as m
from service.store.writes import save_windows
from tests.helpers.store import window

NOW = datetime(2027, 1, 15, 8, 0, tzinfo=UTC)


def _runs(Session, machines=("m1",), per_machine=2) -> dict[str, list[int]]:
    """Store ``per_machine`` runs (3 windows each) per machine; their ids by machine name."""
    items = []
    seq = 0
    for mach in machines:
        for r in range(per_machine):
            for _ in range(3):
                seq += 1
                items.append(window(seq, machine=mach, run_id=f"{mach}:startup:{r}"))
    with Session() as s:
        save_windows(s, items)
        s.commit()
        out: dict[str, list[int]] = {}
        for mach in machines:
            mid = s.scalar(select(m.Machine.id).where(m.Machine.name == mach))
            out[mach] = list(s.scalars(select(m.Run.id).where(m.Run.machine_id == mid).order_by(m.Run.id)))
    return out


def _mid(Session, name="m1") -> int:
    with Session() as s:
        return s.scalar(select(m.Machine.id).where(m.Machine.name == name))


def _enqueue_all(Session, runs):
    with Session() as s:
        for mach, ids in runs.items():
            mid = s.scalar(select(m.Machine.id).where(m.Machine.name == mach))
            for rid in ids:
                queue.enqueue(s, rid, mid, now=NOW)
        s.commit()


def test_enqueue_is_idempotent_by_run(Session):
    runs = _runs(Session)
    mid = _mid(Session)
    with Session() as s:
        assert queue.enqueue(s, runs["m1"][0], mid, now=NOW) is True
        assert queue.enqueue(s, runs["m1"][0], mid, now=NOW) is False
        s.commit()
    with Session() as s:
        assert queue.enqueue(s, runs["m1"][0], mid, now=NOW) is False
        s.commit()
        assert queue.counts(s) == {"queued": 1, "running": 0, "done": 0, "failed": 0}


def test_one_live_job_per_machine_and_oldest_first(Session):
    runs = _runs(Session, machines=("m1", "m2"))
    _enqueue_all(Session, runs)
    a = queue.claim(Session, "a", lease_s=30, now=NOW)
    b = queue.claim(Session, "b", lease_s=30, now=NOW)
    assert a.run_id == runs["m1"][0]
    assert b.run_id == runs["m2"][0]  # m1 is busy: the other machine's job
    assert queue.claim(Session, "c", lease_s=30, now=NOW) is None  # both machines busy
    with Session() as s:
        assert queue.take_for_finish(s, a, model_version=1, now=NOW)
        s.commit()
    c = queue.claim(Session, "c", lease_s=30, now=NOW)
    assert c.run_id == runs["m1"][1] and c.attempts == 1


def test_a_dead_process_job_is_reclaimed_after_its_lease_and_the_stale_owner_cannot_finish(Session):
    runs = _runs(Session, per_machine=1)
    _enqueue_all(Session, runs)
    a = queue.claim(Session, "dead", lease_s=10, now=NOW)
    assert queue.claim(Session, "b", lease_s=10, now=NOW + timedelta(seconds=9)) is None  # lease still live
    b = queue.claim(Session, "b", lease_s=10, now=NOW + timedelta(seconds=11))
    assert b.id == a.id and b.attempts == 2
    assert not queue.renew(Session, a, lease_s=10, now=NOW + timedelta(seconds=12))
    with Session() as s:
        assert not queue.take_for_finish(s, a, model_version=1, now=NOW)  # the stale owner stores nothing
        s.rollback()
    assert queue.fail(Session, a, "late", now=NOW, retry=True) is None
    assert queue.renew(Session, b, lease_s=10, now=NOW + timedelta(seconds=12))
    with Session() as s:
        assert queue.take_for_finish(s, b, model_version=1, now=NOW)
        s.commit()
        job = s.scalar(select(m.DiagnosisJob))
        assert (job.state, job.attempts, job.lease_owner) == ("done", 2, None)


def test_retries_are_bounded(Session):
    runs = _runs(Session, per_machine=1)
    _enqueue_all(Session, runs)
    t = NOW
    for attempt in range(1, queue.MAX_ATTEMPTS + 1):
        c = queue.claim(Session, "w", lease_s=10, now=t)
        assert c is not None and c.attempts == attempt
        want = "queued" if attempt < queue.MAX_ATTEMPTS else "failed"
        assert queue.fail(Session, c, f"boom {attempt}", now=t, retry=True) == want
    assert queue.claim(Session, "w", lease_s=10, now=t) is None
    with Session() as s:
        job = s.scalar(select(m.DiagnosisJob))
        assert (job.state, job.error) == ("failed", f"boom {queue.MAX_ATTEMPTS}")


def test_a_bad_record_fails_at_once_and_a_job_dying_every_time_fails_after_max_attempts(Session):
    runs = _runs(Session, machines=("m1", "m2"), per_machine=1)
    _enqueue_all(Session, runs)
    c = queue.claim(Session, "w", lease_s=10, now=NOW)
    assert queue.fail(Session, c, "record too short", now=NOW, retry=False) == "failed"
    t = NOW
    for _ in range(queue.MAX_ATTEMPTS):  # m2's job: its process dies every time
        assert queue.claim(Session, "w", lease_s=10, now=t) is not None
        t += timedelta(seconds=11)
    assert queue.claim(Session, "w", lease_s=10, now=t) is None
    with Session() as s:
        states = sorted((j.state, j.error or "") for j in s.scalars(select(m.DiagnosisJob)))
    assert states[0] == ("failed", "record too short")
    assert states[1][0] == "failed" and "died" in states[1][1]


def test_concurrent_claimers_never_take_two_jobs_of_one_machine(Session):
    runs = _runs(Session, machines=("m1", "m2", "m3"), per_machine=3)
    _enqueue_all(Session, runs)
    got: list = []
    lock = threading.Lock()

    def claimer(name):
        for _ in range(4):
            c = queue.claim(Session, name, lease_s=60, now=NOW)
            if c is not None:
                with lock:
                    got.append(c)

    threads = [threading.Thread(target=claimer, args=(f"c{i}",)) for i in range(6)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert sorted(c.machine_id for c in got) == sorted({c.machine_id for c in got})  # one per machine
    assert len(got) == 3
