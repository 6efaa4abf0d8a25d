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

from collections.abc import Iterator, Sequence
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


def _delete(session: Session, where) -> tuple[int, int]:
    """DELETE the unprotected rows matching ``where``; (rows, compressed bytes) it removed."""
    res = session.execute(delete(S).where(where, _unprotected()).returning(func.length(S.data)))
    sizes = res.scalars().all()
    return len(sizes), int(sum(sizes))


def _delete_units(session: Session, runs: Sequence[int], ids: Sequence[int]) -> tuple[int, int]:
    """Delete whole runs and single steady rows (ids); (rows, bytes)."""
    rows = size = 0
    for col, keys in ((S.run_id, list(runs)), (S.id, list(ids))):
        for i in range(0, len(keys), _CHUNK):
            n, b = _delete(session, col.in_(keys[i:i + _CHUNK]))
            rows, size = rows + n, size + b
    return rows, size


def _sizes(session: Session) -> tuple[int, int]:
    """(rows, compressed bytes) of the archive: one scan, done once per prune."""
    rows, size = session.execute(select(func.count(S.id), func.coalesce(func.sum(func.length(S.data)), 0))).one()
    return int(rows), int(size)


def _protected_bytes(session: Session) -> int:
    return int(session.scalar(select(func.coalesce(func.sum(func.length(S.data)), 0))
                              .where(S.run_id.in_(_protected_run_ids()))) or 0)


def _runs_oldest_first(session: Session) -> list[tuple[int, int, int, int]]:
    """Unprotected runs as (first t0_ns, last t0_ns, run id, compressed bytes), oldest first (a
    few per machine and day: loaded at once)."""
    prot = protected_runs(session)
    rows = session.execute(select(func.min(S.t0_ns), func.max(S.t0_ns), S.run_id, func.sum(func.length(S.data)))
                           .where(S.run_id.is_not(None)).group_by(S.run_id)).all()
    return sorted((int(a), int(b), int(r), int(n)) for a, b, r, n in rows if r not in prot)


def _steady_oldest_first(session: Session, page: int = 5000) -> Iterator[tuple[int, int, int]]:
    """Rows outside any run as (t0_ns, id, compressed bytes), oldest first, paged on the t0 index
    (millions of them: never loaded at once)."""
    after: tuple[int, int] | None = None
    while True:
        q = select(S.t0_ns, S.id, func.length(S.data)).where(S.run_id.is_(None))
        if after is not None:
            q = q.where((S.t0_ns > after[0]) | ((S.t0_ns == after[0]) & (S.id > after[1])))
        rows = session.execute(q.order_by(S.t0_ns, S.id).limit(page)).all()
        yield from ((int(t), int(i), int(n)) for t, i, n in rows)
        if len(rows) < page:
            return
        after = (rows[-1][0], rows[-1][1])


def _oldest_first(session: Session) -> Iterator[tuple[int, str, int, int]]:
    """Deletable units, oldest first by their first sample: (t0_ns, 'run' | 'window', id, bytes)."""
    runs = iter(_runs_oldest_first(session))
    steady = _steady_oldest_first(session)
    r, w = next(runs, None), next(steady, None)
    while r is not None or w is not None:
        if w is None or (r is not None and r[0] <= w[0]):
            assert r is not None
            yield r[0], "run", r[2], r[3]
            r = next(runs, None)
        else:
            yield w[0], "window", w[1], w[2]
            w = next(steady, None)


def prune(session: Session, keep_days: float | None = None, max_bytes: int | None = None,
          now: datetime | None = None) -> PruneResult:
    """Delete archived samples older than ``keep_days`` days, then the oldest until the archive's
    compressed size is at most ``max_bytes``; never protected ones (module docstring). None: no
    limit of that kind. Sizes are those seen by this transaction. The caller commits."""
    if keep_days is not None and not keep_days >= 0:
        raise ValueError(f"keep_days must be >= 0, not {keep_days}")
    if max_bytes is not None and max_bytes < 0:
        raise ValueError(f"max_bytes must be >= 0, not {max_bytes}")
    rows, size = _sizes(session)
    deleted_rows = deleted_bytes = deleted_runs = 0
    if keep_days is not None:
        now_ns = to_ns(now or datetime.now(UTC))
        assert now_ns is not None
        cutoff = now_ns - int(keep_days * NS_PER_DAY)
        old_runs = [r[2] for r in _runs_oldest_first(session) if r[1] < cutoff]  # every sample older
        n, b = _delete_units(session, old_runs, [])
        n2, b2 = _delete(session, S.run_id.is_(None) & (S.t0_ns < cutoff))  # on the t0 index
        deleted_rows, deleted_bytes, deleted_runs = n + n2, b + b2, len(old_runs)
    if max_bytes is not None and size - deleted_bytes > max_bytes:
        excess = size - deleted_bytes - max_bytes
        runs: list[int] = []
        ids: list[int] = []
        for _, kind, key, nbytes in _oldest_first(session):
            if excess <= 0:
                break
            (runs if kind == "run" else ids).append(key)
            excess -= nbytes
        n, b = _delete_units(session, runs, ids)
        deleted_rows, deleted_bytes, deleted_runs = deleted_rows + n, deleted_bytes + b, deleted_runs + len(runs)
    kept = size - deleted_bytes
    return PruneResult(deleted_rows=deleted_rows, deleted_bytes=deleted_bytes, deleted_runs=deleted_runs,
                       kept_rows=rows - deleted_rows, kept_bytes=kept, protected_bytes=_protected_bytes(session),
                       cap_met=max_bytes is None or kept <= max_bytes)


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
    rows, size = _sizes(session)
    prot = _protected_bytes(session)
    held = set(session.scalars(select(S.run_id).where(S.run_id.is_not(None)).distinct()))
    return ArchiveStats(rows=rows, transient_rows=int(by_kind.get("transient", 0)),
                        steady_rows=int(by_kind.get("steady", 0)), runs=int(runs), raw_bytes=int(raw),
                        stored_bytes=size, ratio=round(size / raw, 4) if raw else None,
                        protected_runs=len(held & protected_runs(session)), protected_bytes=prot,
                        oldest_t0_ns=oldest, newest_t0_ns=newest)
