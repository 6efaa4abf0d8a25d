"""Weekly range partitions of the PostgreSQL ``poles`` table (no-op on SQLite).

A partition covers [k W, (k+1) W) of ``t_ns`` with W one week in nanoseconds. It is created on first
sight of a week inside the writer's own transaction (a savepoint, so a failure only costs the
partition); if it cannot be made (lock timeout, or the default partition already holds rows of that
week) the rows go to ``poles_default``, which is correct, just slower to query.
"""
from __future__ import annotations

import logging
from collections.abc import Iterable

from sqlalchemy import text
from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session

WEEK_NS = 7 * 86_400 * 1_000_000_000
_log = logging.getLogger("polewatch.store.partitions")
_known: dict[str, set[int]] = {}  # database url -> weeks that exist (or cannot be made)


def partition_name(week: int) -> str:
    return f"poles_w{week}"


def ensure_pole_partitions(session: Session, t_ns: Iterable[int], *, lock_timeout_ms: int = 2000) -> None:
    """Make sure a weekly partition exists for every time in ``t_ns`` [UTC ns]."""
    bind = session.get_bind()
    if bind.dialect.name != "postgresql":
        return
    key = bind.engine.url.render_as_string(hide_password=True)
    known = _known.setdefault(key, set())
    for week in sorted({t // WEEK_NS for t in t_ns} - known):
        name = partition_name(week)
        exists = session.execute(text("SELECT to_regclass(:n) IS NOT NULL"), {"n": name}).scalar_one()
        if not exists:
            try:
                with session.begin_nested():
                    session.execute(text(f"SET LOCAL lock_timeout = {int(lock_timeout_ms)}"))
                    session.execute(text(
                        f"CREATE TABLE IF NOT EXISTS {name} PARTITION OF poles "
                        f"FOR VALUES FROM ({week * WEEK_NS}) TO ({(week + 1) * WEEK_NS})"))
                    # a point belongs to one machine: tell the planner (see migration 0002)
                    session.execute(text(f"CREATE STATISTICS IF NOT EXISTS {name}_machine_point (dependencies) "
                                         f"ON machine_id, point_id FROM {name}"))
                    session.execute(text("SET LOCAL lock_timeout = DEFAULT"))
            except DBAPIError as exc:  # rows of this week stay in poles_default
                _log.warning("pole partition %s not created (%s); using poles_default", name, exc.orig)
        known.add(week)


def forget_partitions() -> None:
    """Drop the cache (tests that recreate databases under the same url)."""
    _known.clear()
