"""Bulk ingest for the worker: :func:`service.store.repository.save_windows` with the site /
machine / point ids resolved from a cache instead of a query per point and batch.

``save_windows_cached(session, items, ids)`` writes exactly what ``save_windows`` (and so
``save_window`` item by item) writes: one run upsert per (machine, run), one multi-row
``INSERT ... ON CONFLICT (point_id, seq) DO NOTHING RETURNING`` for the windows, one multi-row
INSERT of the poles of the new windows, one upsert of the mode-track summaries.

:class:`PointIds` is the cache. Ids seen for the first time in a transaction are kept apart until
:meth:`PointIds.commit` (call it after the transaction committed; :meth:`PointIds.discard` after a
rollback), so an id of a row that a failed transaction created is never served later.
"""
from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy.orm import Session

from schemas.poles import PoleFrame
from schemas.wire import WindowHeader
from service.store.repository import (
    _cached, _check_frames, _t1, _upsert_run, ensure_point, insert_pole_rows, pole_rows,
)

__all__ = ["PointIds", "save_windows_cached"]

Key = tuple[str, str, str]


class PointIds:
    """(site, machine, point) names -> (site_id, machine_id, point_id), created on first sight."""

    def __init__(self) -> None:
        self._known: dict[Key, tuple[int, int, int]] = {}
        self._pending: dict[Key, tuple[int, int, int]] = {}

    def get(self, session: Session, key: Key) -> tuple[int, int, int]:
        ids = self._known.get(key) or self._pending.get(key)
        if ids is None:
            ids = self._pending[key] = ensure_point(session, *key)
        return ids

    def commit(self) -> None:
        """The transaction that resolved the pending ids committed: keep them."""
        self._known.update(self._pending)
        self._pending.clear()

    def discard(self) -> None:
        """The transaction rolled back (or the store may have changed under us): forget pending ids."""
        self._pending.clear()

    def clear(self) -> None:
        self._known.clear()
        self._pending.clear()

    def __len__(self) -> int:
        return len(self._known)


def save_windows_cached(session: Session, items: Sequence[tuple[WindowHeader, Sequence[PoleFrame]]],
                        ids: PointIds) -> list[tuple[bool, int, int]]:
    """Store windows and their pole frames; per item ``(new, machine_id, point_id)``.

    Idempotent by (point, seq) like :func:`service.store.repository.save_windows`: a (point, seq)
    already stored, or repeated inside ``items``, is written once (the first time) and reported
    ``new = False`` afterwards.
    """
    if not items:
        return []
    for header, frames in items:
        _check_frames(header, frames)
    pids = [ids.get(session, (h.site, h.machine, h.point)) for h, _ in items]
    runs: dict[tuple[int, str], list] = {}
    for (header, _), (_, mid, _) in zip(items, pids):
        if header.run_id:
            t0, t1, rpm = header.t0_ns, _t1(header), header.speed_rpm
            r = runs.setdefault((mid, header.run_id), [header.state.value, t0, t1, rpm, rpm, t1])
            if t1 >= r[5]:
                r[0], r[5] = header.state.value, t1
            r[1], r[2], r[3], r[4] = min(r[1], t0), max(r[2], t1), min(r[3], rpm), max(r[4], rpm)
    run_ids = {k: _upsert_run(session, k[0], k[1], r[0], r[1], r[2], r[3], r[4]) for k, r in runs.items()}

    first: dict[tuple[int, int], int] = {}
    values = []
    for i, ((header, _), (_, mid, pid)) in enumerate(zip(items, pids)):
        if (pid, header.seq) in first:
            continue
        first[(pid, header.seq)] = i
        values.append(dict(point_id=pid, seq=header.seq, t0_ns=header.t0_ns, t1_ns=_t1(header),
                           speed_rpm=header.speed_rpm, state=header.state.value,
                           quality=[q.value for q in header.quality], ok=header.ok,
                           run_id=run_ids.get((mid, header.run_id)) if header.run_id else None))
    stmt = _cached(session, "window", lambda ins: ins.on_conflict_do_nothing(index_elements=["point_id", "seq"])
                   .returning(ins.table.c.id, ins.table.c.point_id, ins.table.c.seq))
    values.sort(key=lambda v: (v["point_id"], v["seq"]))  # one lock order for all writers: no deadlocks
    new = {(pid, seq): wid for wid, pid, seq in session.execute(stmt, values)}
    result = [(False, mid, pid) for _, mid, pid in pids]
    rows: list[dict] = []
    # items order, not RETURNING order: the pole ids then follow the windows as save_windows' do
    for (pid, seq), i in first.items():
        wid = new.get((pid, seq))
        if wid is None:
            continue
        header, frames = items[i]
        mid = pids[i][1]
        result[i] = (True, mid, pid)
        rows += pole_rows(header, frames, wid, mid, pid)
    insert_pole_rows(session, rows)
    return result
