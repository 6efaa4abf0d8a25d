"""Retention of the transient archive (issue #16): :func:`prune` by age and by a size cap, oldest
first, and :func:`archive_stats`.

Units of deletion: a run's samples go together (a run record with holes in it helps no one), and
a window outside any run (the steady decimation) goes alone. Oldest first by the unit's first
sample. Never deleted, whatever the age or the cap:

* the samples of a run whose diagnosis job is queued or running (``diagnosis_jobs.state``);
* the samples of a run that is not closed yet (``runs.closed`` false: it may still grow and its
  diagnosis is still to come).

The protection is part of every DELETE statement itself (not only of the plan), so a job queued
while a prune runs is honoured as soon as its transaction has committed. The cap counts the
compressed bytes (``length(data)``) of every row, protected ones included; when the protected
samples alone exceed it, the result says so (``cap_met`` false) instead of deleting them.

The caller commits (``polewatch archive prune``, the worker's periodic pruning).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from service.store import models as m
from service.store.times import to_ns

__all__ = ["PruneResult", "ArchiveStats", "prune", "archive_stats", "protected_runs", "ACTIVE_JOB_STATES"]

ACTIVE_JOB_STATES = ("queued", "running")
_CHUNK = 500  # ids per DELETE statement (SQLite's bound-parameter limit is far above)
NS_PER_DAY = 86_400 * 10**9

S = m.WindowSamples


@dataclass(frozen=True)
class PruneResult:
    deleted_rows: int
    deleted_bytes: int     # compressed bytes freed
    deleted_runs: int      # runs whose samples went
    kept_rows: int
    kept_bytes: int        # compressed bytes left
    protected_bytes: int   # of which protected (queued/running diagnosis, or run not closed)
    cap_met: bool          # False: the protected samples alone exceed max_bytes

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _protected_run_ids():
    """Runs whose samples must stay: a queued or running diagnosis, or not closed yet."""
    jobs = select(m.DiagnosisJob.run_id).where(m.DiagnosisJob.state.in_(ACTIVE_JOB_STATES))
    open_runs = select(m.Run.id).where(m.Run.closed.is_(False))
    return jobs.union(open_runs)


def protected_runs(session: Session) -> set[int]:
    return set(session.scalars(_protected_run_ids()))


def _unprotected():
    """The WHERE clause every DELETE carries (see the module docstring)."""
    return (S.run_id.is_(None)) | (S.run_id.not_in(_protected_run_ids()))


def _delete_ids(session: Session, ids: Sequence[int]) -> int:
    n = 0
    for i in range(0, len(ids), _CHUNK):
        res: Any = session.execute(delete(S).where(S.id.in_(ids[i:i + _CHUNK]), _unprotected()))
        n += res.rowcount or 0
    return n


def _delete_runs(session: Session, run_ids: Sequence[int]) -> int:
    n = 0
    for i in range(0, len(run_ids), _CHUNK):
        res: Any = session.execute(delete(S).where(S.run_id.in_(run_ids[i:i + _CHUNK]), _unprotected()))
        n += res.rowcount or 0  # a CursorResult: rows the DELETE removed
    return n


def _sizes(session: Session) -> tuple[int, int, int]:
    """(rows, compressed bytes, protected compressed bytes) of the archive."""
    rows, size = session.execute(select(func.count(S.id), func.coalesce(func.sum(func.length(S.data)), 0))).one()
    prot = session.scalar(select(func.coalesce(func.sum(func.length(S.data)), 0))
                          .where(S.run_id.in_(_protected_run_ids())))
    return int(rows), int(size), int(prot or 0)


def _units_oldest_first(session: Session, cutoff_ns: int | None = None):
    """Deletable units, oldest first, as (first t0_ns, kind, id, compressed bytes, rows): kind
    'run' (id = run id) or 'window' (id = window_samples id). With ``cutoff_ns`` only units whose
    every sample is older than it."""
    prot = protected_runs(session)
    runs = session.execute(select(S.run_id, func.min(S.t0_ns), func.max(S.t0_ns), func.sum(func.length(S.data)),
                                  func.count(S.id)).where(S.run_id.is_not(None)).group_by(S.run_id)).all()
    units = [(t_first, "run", rid, int(size), int(n)) for rid, t_first, t_last, size, n in runs
             if rid not in prot and (cutoff_ns is None or t_last < cutoff_ns)]
    q = select(S.t0_ns, S.id, func.length(S.data)).where(S.run_id.is_(None))
    if cutoff_ns is not None:
        q = q.where(S.t0_ns < cutoff_ns)
    units += [(t, "window", i, int(size), 1) for t, i, size in session.execute(q)]
    units.sort()
    return units


def _delete_units(session: Session, units) -> tuple[int, int]:
    """Delete the units; (rows deleted, runs touched)."""
    runs = [u[2] for u in units if u[1] == "run"]
    ids = [u[2] for u in units if u[1] == "window"]
    return _delete_runs(session, runs) + _delete_ids(session, ids), len(runs)


def prune(session: Session, keep_days: float | None = None, max_bytes: int | None = None,
          now: datetime | None = None) -> PruneResult:
    """Delete archived samples older than ``keep_days`` days, then the oldest until the archive's
    compressed size is at most ``max_bytes``; never protected ones (module docstring). None: no
    limit of that kind. The caller commits."""
    if keep_days is not None and not keep_days >= 0:
        raise ValueError(f"keep_days must be >= 0, not {keep_days}")
    if max_bytes is not None and max_bytes < 0:
        raise ValueError(f"max_bytes must be >= 0, not {max_bytes}")
    rows0, size0, _ = _sizes(session)
    deleted_rows = deleted_runs = 0
    if keep_days is not None:
        now_ns = to_ns(now or datetime.now(UTC))
        assert now_ns is not None
        n, r = _delete_units(session, _units_oldest_first(session, now_ns - int(keep_days * NS_PER_DAY)))
        deleted_rows, deleted_runs = deleted_rows + n, deleted_runs + r
    rows, size, prot = _sizes(session)
    if max_bytes is not None and size > max_bytes:
        excess, take = size - max_bytes, []
        for u in _units_oldest_first(session):
            if excess <= 0:
                break
            take.append(u)
            excess -= u[3]
        n, r = _delete_units(session, take)
        deleted_rows, deleted_runs = deleted_rows + n, deleted_runs + r
        rows, size, prot = _sizes(session)
    return PruneResult(deleted_rows=deleted_rows, deleted_bytes=size0 - size, deleted_runs=deleted_runs,
                       kept_rows=rows, kept_bytes=size, protected_bytes=prot,
                       cap_met=max_bytes is None or size <= max_bytes)


@dataclass(frozen=True)
class ArchiveStats:
    rows: int
    transient_rows: int
    steady_rows: int
    runs: int
    raw_bytes: int       # float32 size of the archived samples
    stored_bytes: int    # compressed
    ratio: float | None  # stored / raw
    protected_runs: int
    protected_bytes: int
    oldest_t0_ns: int | None
    newest_t0_ns: int | None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def archive_stats(session: Session) -> ArchiveStats:
    """What the archive holds (``polewatch archive stats``)."""
    by_kind = dict(session.execute(select(S.kind, func.count(S.id)).group_by(S.kind)).all())
    raw, oldest, newest, runs = session.execute(
        select(func.coalesce(func.sum(S.raw_bytes), 0), func.min(S.t0_ns), func.max(S.t0_ns),
               func.count(S.run_id.distinct()))).one()
    rows, size, prot = _sizes(session)
    held = set(session.scalars(select(S.run_id).where(S.run_id.is_not(None)).distinct()))
    return ArchiveStats(rows=rows, transient_rows=int(by_kind.get("transient", 0)),
                        steady_rows=int(by_kind.get("steady", 0)), runs=int(runs), raw_bytes=int(raw),
                        stored_bytes=size, ratio=round(size / raw, 4) if raw else None,
                        protected_runs=len(held & protected_runs(session)), protected_bytes=prot,
                        oldest_t0_ns=oldest, newest_t0_ns=newest)
