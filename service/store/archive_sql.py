"""The transient archive's INSERT, one statement per batch that finds the window ids itself:
``INSERT INTO window_samples ... SELECT windows.id, windows.run_id, ... WHERE (point_id, epoch, seq)
matches ... ON CONFLICT (window_id) DO NOTHING``, so archiving costs no extra round trip for the
ids (the worker's writer does not hand them out).

* PostgreSQL: the rows as binary arrays joined by ``unnest`` (constant text: psycopg prepares it
  once per connection, as :mod:`service.store.pgbulk`), ``RETURNING`` the rows let in;
* elsewhere (SQLite): the same INSERT ... SELECT per row, run by the driver's executemany (one
  C-level loop); the count is the rowcount.

Rows go in sorted by (point_id, epoch, seq), the windows' lock order.
"""
from __future__ import annotations

import functools
import json
import struct
import weakref
from typing import Any

from psycopg.adapt import Dumper
from psycopg.pq import Format
from sqlalchemy import text
from sqlalchemy.orm import Session

from service.store import pgarrays
from service.store.pgbulk import arrays, cursor_of

__all__ = ["insert_samples"]

_COLS = ("machine_id", "point_id", "kind", "t0_ns", "fs", "n", "channels", "units", "codec", "raw_bytes", "data")

_GENERIC = text(
    f"INSERT INTO window_samples (window_id, run_id, {', '.join(_COLS)}) "
    f"SELECT w.id, w.run_id, {', '.join(':' + c for c in _COLS)} FROM windows w "
    "WHERE w.point_id = :point_id AND w.epoch = :epoch AND w.seq = :seq "
    "ON CONFLICT (window_id) DO NOTHING")

_PG_COLS = (("point_id", "int4"), ("epoch", "int8"), ("seq", "int8"), ("machine_id", "int4"), ("kind", "text"),
            ("t0_ns", "int8"), ("fs", "float8"), ("n", "int4"), ("channels", "text"), ("units", "text"),
            ("codec", "text"), ("raw_bytes", "int4"))
_PG = (
    f"INSERT INTO window_samples (window_id, run_id, {', '.join(_COLS)}) "
    "SELECT w.id, w.run_id, v.machine_id, v.point_id, v.kind, v.t0_ns, v.fs, v.n, v.channels::json, v.units::json, "
    "v.codec, v.raw_bytes, v.data "
    f"FROM unnest({', '.join(f'%b::{t}[]' for _, t in _PG_COLS)}, %b::bytea[]) "
    f"AS v({', '.join(c for c, _ in _PG_COLS)}, data) "
    # LATERAL: one unique-index lookup per row (see service.store.orders._INSERT_KEYED_PG)
    "CROSS JOIN LATERAL (SELECT id, run_id FROM windows WHERE point_id = v.point_id AND epoch = v.epoch "
    "AND seq = v.seq) w "
    "ORDER BY v.point_id, v.epoch, v.seq ON CONFLICT (window_id) DO NOTHING RETURNING window_id")


class Bytea(pgarrays.Text):
    """A bytea[] parameter in the binary array format (elements as they are)."""

    __slots__ = ()
    elem_oid, array_oid = 17, 1001

    def _body(self, v: list, nulls: bool) -> bytes:
        return b"".join(struct.pack(">i", len(b)) + b for b in v)


class _BytesDumper(Dumper):
    format = Format.BINARY
    oid = Bytea.array_oid

    def dump(self, obj: Bytea) -> bytes:
        return obj.encode()


_registered: weakref.WeakSet = weakref.WeakSet()


def _cursor(session: Session):
    """A cursor on the session's connection that knows the array wrappers and :class:`Bytea`
    (registered on the connection before the cursor copies its adapters)."""
    conn: Any = session.connection().connection.driver_connection  # a psycopg Connection
    if conn not in _registered:  # once per connection, as pgarrays.register
        conn.adapters.register_dumper(Bytea, _BytesDumper)
        _registered.add(conn)
    return cursor_of(session)


@functools.lru_cache(maxsize=256)
def _json(names: tuple[str, ...]) -> str:
    """The JSON text of a channel or unit list (the same few lists on every row)."""
    return json.dumps(list(names))


def insert_samples(session: Session, rows: list[dict[str, Any]]) -> int:
    """Insert ``rows`` (dicts with point_id, epoch, seq and the :data:`_COLS`; channels and units
    as lists) whose window exists; returns the rows written."""
    if not rows:
        return 0
    rows = sorted(rows, key=lambda r: (r["point_id"], r["epoch"], r["seq"]))
    for r in rows:
        r["channels"], r["units"] = _json(tuple(r["channels"])), _json(tuple(r["units"]))
    if session.get_bind().dialect.name == "postgresql":
        with _cursor(session) as cur:
            cur.execute(_PG, [*arrays(rows, _PG_COLS), Bytea([r["data"] for r in rows])])
            return len(cur.fetchall())
    res: Any = session.execute(_GENERIC, rows)
    return int(res.rowcount)
