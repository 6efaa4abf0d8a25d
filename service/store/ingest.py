"""Bulk ingest for the worker: :func:`service.store.writes.save_windows` with the site /
machine / point ids resolved from a cache instead of a query per point and batch.

``save_windows_cached(session, items, ids)`` writes exactly what ``save_windows`` (and so
``save_window`` item by item) writes: one run upsert per (machine, run), one
``INSERT ... ON CONFLICT (point_id, epoch, seq) DO NOTHING RETURNING`` for the windows, one INSERT of
the poles of the new windows, one upsert of the mode-track summaries, one of the hourly rollup.
On PostgreSQL these four are array statements of constant text (:mod:`service.store.pgbulk`,
prepared once per connection); elsewhere SQLAlchemy Core executemany, as ``save_windows``.

:class:`PointIds` is the cache. Ids seen for the first time in a transaction are kept apart until
:meth:`PointIds.commit` (call it after the transaction committed; :meth:`PointIds.discard` after a
rollback), so an id of a row that a failed transaction created is never served later.
"""
from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy.orm import Session

from schemas.poles import PoleFrame
from schemas.wire import WindowHeader
from service.store.pgbulk import PG_WRITER
from service.store.writes import check_frames, ensure_point, store_windows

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

    Idempotent by (point, epoch, seq) like :func:`service.store.writes.save_windows`: a (point, seq)
    already stored, or repeated inside ``items``, is written once (the first time) and reported
    ``new = False`` afterwards.
    """
    for header, frames in items:  # refuse bad frames before anything is created
        check_frames(header, frames)
    pids = [ids.get(session, (h.site, h.machine, h.point)) for h, _ in items]
    writer = PG_WRITER if session.get_bind().dialect.name == "postgresql" else None
    new = store_windows(session, items, pids, writer)
    return [(is_new, mid, pid) for is_new, (_, mid, pid) in zip(new, pids)]
