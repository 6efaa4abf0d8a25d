"""The diagnosis queue in the database (table ``diagnosis_jobs``): enqueue, claim, renew, finish, fail.

- Idempotent by run: ``enqueue`` is ``INSERT ... ON CONFLICT (run_id) DO NOTHING``.
- Claim with a lease: a job is taken when it is queued, or running with its lease over (its
  process died: it is reclaimed). At most one job per machine holds a live lease.
  PostgreSQL: the candidate row ``FOR UPDATE SKIP LOCKED`` (claimers never wait on each other),
  then the machine row ``FOR NO KEY UPDATE SKIP LOCKED`` (two claimers cannot both start a job of
  one machine: the second skips it) and a re-check of that machine's live jobs.
  SQLite: one conditional ``UPDATE ... WHERE id = (SELECT ...) RETURNING`` as the transaction's
  first statement; SQLite runs one writer at a time, so the statement is the whole critical section.
- Every state change of a claimed job is conditional on the lease (``lease_owner``): a process that
  lost its lease (it stalled past it and another took the job) can neither finish nor fail it, so a
  run is never reported twice.
- Bounded retries: ``attempts`` counts claims; a failure that may pass (database, crash) re-queues
  until ``max_attempts``; a job whose process died ``max_attempts`` times is failed at its next claim.

Every function here commits its own transaction (a claim must be visible to other claimers at
once), except :func:`enqueue` (the caller's transaction: a run is closed and queued together).
"""
from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta

from sqlalchemy import and_, exists, or_, select, update
from sqlalchemy.orm import Session, aliased

from service.store import models as m
from service.store.sql import dialect_insert

QUEUED, RUNNING, DONE, FAILED = "queued", "running", "done", "failed"
STATES = (QUEUED, RUNNING, DONE, FAILED)
MAX_ATTEMPTS = 3
J = m.DiagnosisJob


@dataclass(frozen=True)
class Claim:
    """A job this process holds: what the runner needs to diagnose it."""

    id: int
    run_id: int
    machine_id: int
    attempts: int
    owner: str
    lease_until: datetime


def enqueue(session: Session, run_id: int, machine_id: int, *, now: datetime) -> bool:
    """Queue the diagnosis of a run; False when it already has a job (any state). Does not commit."""
    ins = dialect_insert(session, J).values(run_id=run_id, machine_id=machine_id, state=QUEUED, attempts=0,
                                            created_at=now).on_conflict_do_nothing(index_elements=["run_id"])
    return session.execute(ins.returning(J.id)).first() is not None


def _claimable(now: datetime, max_attempts: int):
    """Queued, or running with its lease over; with attempts left."""
    return and_(or_(J.state == QUEUED, and_(J.state == RUNNING, J.lease_until < now)), J.attempts < max_attempts)


def _machine_busy(now: datetime, job_id_col, machine_id_col):
    other = aliased(J)
    return exists().where(other.machine_id == machine_id_col, other.state == RUNNING, other.lease_until >= now,
                          other.id != job_id_col)


def claim(session_factory, owner: str, *, lease_s: float, now: datetime,
          max_attempts: int = MAX_ATTEMPTS, machines=None) -> Claim | None:
    """Take the oldest claimable job of a machine with no live job; None when there is none.

    ``machines``: only jobs of these machine ids (None: any). Fails (state failed) the jobs whose
    process died ``max_attempts`` times first.
    """
    expire_dead(session_factory, now=now, max_attempts=max_attempts)
    until = now + timedelta(seconds=lease_s)
    with session_factory() as s:
        if s.get_bind().dialect.name == "postgresql":
            got = _claim_pg(s, owner, until, now, max_attempts, machines)
        else:
            got = _claim_sqlite(s, owner, until, now, max_attempts, machines)
        s.commit()
    if got is None:
        return None
    job_id, run_id, machine_id, attempts = got
    return Claim(job_id, run_id, machine_id, attempts, owner, until)


def _claim_values(owner: str, until: datetime, now: datetime) -> dict:
    return dict(state=RUNNING, lease_owner=owner, lease_until=until, started_at=now, attempts=J.attempts + 1,
                error=None)


def _claim_sqlite(s: Session, owner, until, now, max_attempts, machines):
    pick = select(J.id).where(_claimable(now, max_attempts), ~_machine_busy(now, J.id, J.machine_id))
    if machines is not None:
        pick = pick.where(J.machine_id.in_(list(machines)))
    pick = pick.order_by(J.id).limit(1).scalar_subquery()
    stmt = (update(J).where(J.id == pick).values(**_claim_values(owner, until, now))
            .returning(J.id, J.run_id, J.machine_id, J.attempts))
    row = s.execute(stmt).first()
    return tuple(row) if row is not None else None


def _claim_pg(s: Session, owner, until, now, max_attempts, machines):
    skipped: set[int] = set()
    for _ in range(16):  # a few machines may be busy or being claimed; try the next ones
        q = select(J.id, J.machine_id).where(_claimable(now, max_attempts), ~_machine_busy(now, J.id, J.machine_id))
        if machines is not None:
            q = q.where(J.machine_id.in_(list(machines)))
        if skipped:
            q = q.where(J.machine_id.not_in(skipped))
        cand = s.execute(q.order_by(J.id).limit(1).with_for_update(skip_locked=True, of=J)).first()
        if cand is None:
            return None
        job_id, machine_id = cand
        locked = s.execute(select(m.Machine.id).where(m.Machine.id == machine_id)
                           .with_for_update(skip_locked=True, key_share=True)).scalar_one_or_none()
        # the machine lock taken, its live jobs are what committed claimers left: look again
        busy = locked is None or s.execute(select(exists().where(J.machine_id == machine_id, J.state == RUNNING,
                                                                 J.lease_until >= now, J.id != job_id))).scalar()
        if busy:
            skipped.add(machine_id)
            continue
        row = s.execute(update(J).where(J.id == job_id).values(**_claim_values(owner, until, now))
                        .returning(J.id, J.run_id, J.machine_id, J.attempts)).first()
        return tuple(row)
    return None


def expire_dead(session_factory, *, now: datetime, max_attempts: int = MAX_ATTEMPTS) -> int:
    """Fail the jobs whose lease ran out ``max_attempts`` times (their process died each time)."""
    with session_factory() as s:
        n = s.execute(update(J).where(J.state == RUNNING, J.lease_until < now, J.attempts >= max_attempts)
                      .values(state=FAILED, finished_at=now, lease_owner=None, lease_until=None,
                              error=f"the diagnosing process died or stalled {max_attempts} times (lease expired)")
                      ).rowcount
        s.commit()
    return n


def _mine(c: Claim):
    return and_(J.id == c.id, J.state == RUNNING, J.lease_owner == c.owner)


def renew(session_factory, c: Claim, *, lease_s: float, now: datetime) -> bool:
    """Extend the lease; False when the job is no longer this process's (it must stop)."""
    with session_factory() as s:
        n = s.execute(update(J).where(_mine(c)).values(lease_until=now + timedelta(seconds=lease_s))).rowcount
        s.commit()
    return n == 1


def take_for_finish(session: Session, c: Claim, *, model_version: int | None, now: datetime) -> bool:
    """In the caller's transaction: mark the job done if it is still this process's (row locked until
    commit); False when the lease was lost: the caller must roll back and store nothing."""
    n = session.execute(update(J).where(_mine(c)).values(state=DONE, finished_at=now, lease_owner=None,
                                                         lease_until=None, model_version=model_version,
                                                         error=None)).rowcount
    return n == 1


def set_report(session: Session, job_id: int, report_id: int) -> None:
    session.execute(update(J).where(J.id == job_id).values(report_id=report_id))


def fail(session_factory, c: Claim, error: str, *, now: datetime, retry: bool,
         max_attempts: int = MAX_ATTEMPTS, model_version: int | None = None) -> str | None:
    """Record a failed attempt: re-queued when ``retry`` and attempts are left, else failed.
    The new state, or None when the job was no longer this process's."""
    state = QUEUED if retry and c.attempts < max_attempts else FAILED
    with session_factory() as s:
        n = s.execute(update(J).where(_mine(c)).values(
            state=state, error=error[:4000], lease_owner=None, lease_until=None, model_version=model_version,
            finished_at=now if state == FAILED else None)).rowcount
        s.commit()
    return state if n == 1 else None


def counts(session: Session) -> dict[str, int]:
    """{state: number of jobs} (every state present, 0 when none)."""
    from sqlalchemy import func

    got = dict(session.execute(select(J.state, func.count()).group_by(J.state)).all())
    return {st: int(got.get(st, 0)) for st in STATES}
