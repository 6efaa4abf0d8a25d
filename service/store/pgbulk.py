"""PostgreSQL bulk statements for the worker's ingest: one statement per table and batch, whatever
the batch size, with the rows passed as binary arrays (:mod:`service.store.pgarrays`) and expanded by ``unnest``.

Why: SQLAlchemy's executemany ("insertmanyvalues") renders a new multi-row VALUES text for every
batch size; psycopg parses each such text anew and the server plans it anew. With arrays the text
is constant, so psycopg prepares it once per connection (server-side prepared statement) and the
per-batch cost is the row data only. The statements run on the session's own connection, inside
its transaction.

:class:`PgWriter` is a drop-in for :class:`service.store.writes.CoreWriter`, in two
statements per batch (windows; poles with their rollups):
:func:`service.store.writes.store_windows` decides what to write, this only writes it.
Lock order is kept: rows go in sorted by their unique key (``ORDER BY`` the key over the unnest),
as the Core statements' parameters are.
"""
from __future__ import annotations

import json

from sqlalchemy.orm import Session

from service.store import pgarrays

__all__ = ["PgWriter", "arrays", "cursor_of", "PG_WRITER"]


def cursor_of(session: Session):
    """A psycopg cursor on the session's connection (its current transaction)."""
    conn = session.connection().connection.driver_connection
    pgarrays.register(conn)
    return conn.cursor()


ARRAY = {"int4": pgarrays.I4, "int8": pgarrays.I8, "float8": pgarrays.F8, "text": pgarrays.Text,
         "bool": pgarrays.Bool, "timestamptz": pgarrays.Ts}


def arrays(rows: list[dict], cols: tuple[tuple[str, str], ...]) -> list:
    """One typed array parameter per (column, type) of ``cols``, from the dicts ``rows``."""
    return [ARRAY[t]([r[c] for r in rows]) for c, t in cols]


def _unnest(cols: tuple[tuple[str, str], ...]) -> str:
    """``unnest(%s::t1[], ...) AS v(c1, ...)``."""
    return (f"unnest({', '.join(f'%b::{t}[]' for _, t in cols)}) "
            f"AS v({', '.join(c for c, _ in cols)})")


_WINDOW_COLS = (("point_id", "int4"), ("epoch", "int8"), ("seq", "int8"), ("t0_ns", "int8"), ("t1_ns", "int8"),
                ("speed_rpm", "float8"),
                ("state", "text"), ("quality", "text"), ("ok", "bool"), ("run_id", "int4"))
_INSERT_WINDOWS = (
    "INSERT INTO windows (point_id, epoch, seq, t0_ns, t1_ns, speed_rpm, state, quality, ok, run_id) "
    "SELECT point_id, epoch, seq, t0_ns, t1_ns, speed_rpm, state, quality::json, ok, run_id "
    f"FROM {_unnest(_WINDOW_COLS)} ORDER BY point_id, epoch, seq "
    "ON CONFLICT (point_id, epoch, seq) DO NOTHING RETURNING id, point_id, epoch, seq")

_POLE_COLS = (("window_id", "int8"), ("machine_id", "int4"), ("point_id", "int4"), ("t_ns", "int8"),
              ("speed_rpm", "float8"), ("ok", "bool"), ("channel", "text"), ("mode", "int4"), ("f_hz", "float8"),
              ("zeta", "float8"), ("re", "float8"), ("im", "float8"), ("f_sd", "float8"), ("zeta_sd", "float8"),
              ("harmonic", "int4"), ("cov_z_rr", "float8"), ("cov_z_ri", "float8"), ("cov_z_ii", "float8"),
              ("cov_fz_ff", "float8"), ("cov_fz_fz", "float8"), ("cov_fz_zz", "float8"))
_POLE_NAMES = tuple(c for c, _ in _POLE_COLS)
# WITH ORDINALITY + ORDER BY: pole ids are handed out in the rows' order, as the Core insert does
_INSERT_POLES = (
    f"INSERT INTO poles ({', '.join(_POLE_NAMES)}) SELECT {', '.join(_POLE_NAMES)} "
    f"FROM unnest({', '.join(f'%b::{t}[]' for _, t in _POLE_COLS)}) WITH ORDINALITY "
    f"AS v({', '.join(_POLE_NAMES)}, ord) ORDER BY ord")

_TRACK_COLS = (("machine_id", "int4"), ("point_id", "int4"), ("channel", "text"), ("mode", "int4"),
               ("harmonic", "int4"), ("first_t_ns", "int8"), ("last_t_ns", "int8"), ("n", "int4"),
               ("f_sum", "float8"), ("zeta_sum", "float8"))
_TRACK_NAMES = tuple(c for c, _ in _TRACK_COLS)
_UPSERT_TRACKS = (
    f"INSERT INTO mode_tracks AS t ({', '.join(_TRACK_NAMES)}) "
    f"SELECT {', '.join(_TRACK_NAMES)} FROM {_unnest(_TRACK_COLS)} ORDER BY point_id, channel, mode "
    "ON CONFLICT (point_id, channel, mode) DO UPDATE SET "
    "first_t_ns = LEAST(t.first_t_ns, excluded.first_t_ns), last_t_ns = GREATEST(t.last_t_ns, excluded.last_t_ns), "
    "n = t.n + excluded.n, f_sum = t.f_sum + excluded.f_sum, zeta_sum = t.zeta_sum + excluded.zeta_sum, "
    "harmonic = excluded.harmonic")

_HOURLY_COLS = (("machine_id", "int4"), ("hour", "int8"), ("point_id", "int4"), ("channel", "text"), ("mode", "int4"),
                ("ok", "bool"), ("n", "int8"), ("f_sum", "float8"), ("f_sq", "float8"), ("f_min", "float8"),
                ("f_max", "float8"), ("zeta_sum", "float8"), ("zeta_sq", "float8"), ("zeta_min", "float8"),
                ("zeta_max", "float8"), ("t_max_ns", "int8"))
_HOURLY_NAMES = tuple(c for c, _ in _HOURLY_COLS)
_UPSERT_HOURLY = (
    f"INSERT INTO pole_hourly AS h ({', '.join(_HOURLY_NAMES)}) "
    f"SELECT {', '.join(_HOURLY_NAMES)} FROM {_unnest(_HOURLY_COLS)} "
    "ORDER BY machine_id, hour, point_id, channel, mode, ok "
    "ON CONFLICT (machine_id, hour, point_id, channel, mode, ok) DO UPDATE SET "
    "n = h.n + excluded.n, f_sum = h.f_sum + excluded.f_sum, f_sq = h.f_sq + excluded.f_sq, "
    "f_min = LEAST(h.f_min, excluded.f_min), f_max = GREATEST(h.f_max, excluded.f_max), "
    "zeta_sum = h.zeta_sum + excluded.zeta_sum, zeta_sq = h.zeta_sq + excluded.zeta_sq, "
    "zeta_min = LEAST(h.zeta_min, excluded.zeta_min), zeta_max = GREATEST(h.zeta_max, excluded.zeta_max), "
    "t_max_ns = GREATEST(h.t_max_ns, excluded.t_max_ns)")


_INSERT_POLES_ROLLUPS = (f"WITH p AS ({_INSERT_POLES}), h AS ({_UPSERT_HOURLY}) {_UPSERT_TRACKS}")


class PgWriter:
    """:class:`service.store.writes.CoreWriter`'s statements as array statements."""

    def insert_windows(self, session: Session, values: list[dict]) -> dict[tuple[int, int, int], int]:
        rows = [dict(v, quality=json.dumps(v["quality"])) for v in values]
        with cursor_of(session) as cur:
            cur.execute(_INSERT_WINDOWS, arrays(rows, _WINDOW_COLS))
            return {(pid, ep, seq): wid for wid, pid, ep, seq in cur.fetchall()}

    def insert_poles(self, session: Session, rows: list[dict], hourly: list[dict], tracks: list[dict]) -> None:
        """Poles, hourly rollup and mode tracks in one statement (one round trip): the three
        inserts as data-modifying CTEs. They touch three different tables, each in its own key
        order, so running them together changes no lock order."""
        if not (hourly and tracks):  # the derived rows exist whenever pole rows do
            raise ValueError("pole rows without their rollup and track increments")
        with cursor_of(session) as cur:
            cur.execute(_INSERT_POLES_ROLLUPS, arrays(rows, _POLE_COLS) + arrays(hourly, _HOURLY_COLS)
                        + arrays(tracks, _TRACK_COLS))


PG_WRITER = PgWriter()
