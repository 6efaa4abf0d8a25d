"""Order vectors (1X, 2X per window and probe) and slow-roll runout: write, learn, read (issue #16).

Conventions: :mod:`schemas.orders` (complex amplitude ``re + j im`` [m], phase lag). Rows of
``window_orders`` are written by the worker (:mod:`service.worker.orders`) in the transaction of
their window; this module only stores and reads them. None of these functions commits.

Slow-roll runout: at low speed the dynamic response is negligible and what a proximity probe sees
at 1X/2X is the shaft's mechanical and electrical runout (a bow, a scratch, a non-uniform
conductivity), which a measured Bode carries into every speed. Per point, channel and order the
runout vector is

* **learned** by the worker as the running mean of the vectors of quality-OK windows whose speed
  lies in the slow-roll band (default 200-600 rpm, :data:`schemas.orders.SLOW_ROLL_RPM`: above the
  ~2 turns a 1 s window needs, below ~30 % of the first critical of the shipped rigs, 2242 rpm for
  seed-a, where the unbalance response is < 10 % of its value at the critical); the mean forgets
  after ``cap`` windows (weight ``1 / min(n, cap)``) so a runout that changes (a repair) is followed;
* or **set** by an engineer (``PUT /api/v1/machines/{id}/runout``), which learning then leaves alone
  until the engineer asks to learn again.

It is subtracted only where a caller asks (``compensate=True``); stored vectors are never changed.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from datetime import UTC, datetime
from typing import cast

import numpy as np
from sqlalchemy import Table, delete, func, insert, select, text
from sqlalchemy.orm import Session

from schemas.orders import (
    ORBIT_POINTS,
    SLOW_ROLL_RPM,
    BodePoint,
    BodeSeries,
    Orbit,
    RunoutItemIn,
    RunoutList,
    RunoutOut,
    RunoutVector,
)
from service.store import models as m
from service.store.pgbulk import arrays, cursor_of

__all__ = ["insert_order_rows", "insert_window_order_rows", "learn_from_rows", "learn_runouts", "get_runouts",
           "set_runouts", "runout_vectors", "bode_series", "orbit", "RUNOUT_CAP"]

RUNOUT_CAP = 50  # slow-roll windows the learned mean remembers (weight 1 / min(n, cap))
WO = m.WindowOrder
_WO_TABLE = cast(Table, WO.__table__)


def _deg(rad: float) -> float:
    return math.degrees(rad) % 360.0


def _lag(re: float, im: float) -> float:
    """Phase lag [rad, 0..2 pi) of re + j im."""
    return (-math.atan2(im, re)) % (2 * math.pi)


_ORDER_COLS = (("window_id", "int8"), ("machine_id", "int4"), ("point_id", "int4"), ("run_id", "int4"),
               ("t_ns", "int8"), ("speed_rpm", "float8"), ("ok", "bool"), ("channel", "text"), ("order_n", "int4"),
               ("re", "float8"), ("im", "float8"), ("amp_m", "float8"), ("phase_rad", "float8"),
               ("amp_sd", "float8"), ("phase_sd", "float8"))
_ORDER_NAMES = ", ".join(c for c, _ in _ORDER_COLS)
# PostgreSQL: one array statement of constant text (prepared once per connection), as the poles
_INSERT_ORDERS_PG = (f"INSERT INTO window_orders ({_ORDER_NAMES}) SELECT {_ORDER_NAMES} "
                     f"FROM unnest({', '.join(f'%b::{t}[]' for _, t in _ORDER_COLS)}) AS v({_ORDER_NAMES})")


def insert_order_rows(session: Session, rows: list[dict]) -> None:
    """Insert ``window_orders`` rows (dicts of its columns) of new windows."""
    if not rows:
        return
    if session.get_bind().dialect.name == "postgresql":
        with cursor_of(session) as cur:
            cur.execute(_INSERT_ORDERS_PG, arrays(rows, _ORDER_COLS))
    else:
        session.execute(insert(_WO_TABLE), rows)  # Core executemany, not the ORM bulk path


# rows of windows stored in this transaction, named by (point_id, epoch, seq): the window id and run
# id are taken from the window row inside the INSERT (no SELECT round trip to find them first)
_KEY_COLS = (("point_id", "int4"), ("epoch", "int8"), ("seq", "int8"))
_VALUE_COLS = tuple(c for c in _ORDER_COLS if c[0] not in ("window_id", "run_id", "point_id"))
_VALUE_NAMES = [c for c, _ in _VALUE_COLS]
_KEYED_COLS = _KEY_COLS + _VALUE_COLS
_INSERT_KEYED_PG = (
    f"INSERT INTO window_orders (window_id, run_id, point_id, {', '.join(_VALUE_NAMES)}) "
    f"SELECT w.id, w.run_id, v.point_id, {', '.join(f'v.{c}' for c in _VALUE_NAMES)} "
    f"FROM unnest({', '.join(f'%b::{t}[]' for _, t in _KEYED_COLS)}) "
    f"AS v({', '.join(c for c, _ in _KEYED_COLS)}) "
    # LATERAL: one unique-index lookup per row whatever the planner thinks of the table's size (on a
    # fresh store EXPLAIN of the plain join shows a hash join over a scan of all of `windows`, and a
    # plan cached then would keep it as the table grows)
    "CROSS JOIN LATERAL (SELECT id, run_id FROM windows WHERE point_id = v.point_id AND epoch = v.epoch "
    "AND seq = v.seq) w")
_INSERT_KEYED = text(
    f"INSERT INTO window_orders (window_id, run_id, point_id, {', '.join(_VALUE_NAMES)}) "
    f"SELECT w.id, w.run_id, w.point_id, {', '.join(f':{c}' for c in _VALUE_NAMES)} FROM windows w "
    "WHERE w.point_id = :point_id AND w.epoch = :epoch AND w.seq = :seq")


def insert_window_order_rows(session: Session, rows: list[dict]) -> None:
    """Insert ``window_orders`` rows of windows just stored, each naming its window by
    ``point_id, epoch, seq`` (instead of ``window_id, run_id``): ids are read from the window row
    by the INSERT itself. A row whose window is not there is not inserted."""
    if not rows:
        return
    if session.get_bind().dialect.name == "postgresql":
        with cursor_of(session) as cur:
            cur.execute(_INSERT_KEYED_PG, arrays(rows, _KEYED_COLS))
    else:
        session.execute(_INSERT_KEYED, rows)


def _in_band(speed_rpm: float, band: tuple[float, float]) -> bool:
    return band[0] <= speed_rpm <= band[1]


def learn_from_rows(session: Session, rows: Iterable[dict], band: tuple[float, float] = SLOW_ROLL_RPM,
                    cap: int = RUNOUT_CAP) -> int:
    """Update the learned runout vectors with the OK rows whose speed is in the slow-roll ``band``
    [rpm]; vectors an engineer set are left alone. Returns the number of vectors updated."""
    todo: dict[tuple[int, str, int], list[dict]] = {}
    for r in rows:
        if r["ok"] and _in_band(r["speed_rpm"], band):
            todo.setdefault((r["point_id"], r["channel"], r["order_n"]), []).append(r)
    if not todo:
        return 0
    point_ids = sorted({k[0] for k in todo})
    have = {(o.point_id, o.channel, o.order_n): o
            for o in session.scalars(select(m.Runout).where(m.Runout.point_id.in_(point_ids)))}
    now = datetime.now(UTC)
    for key in sorted(todo):  # one lock order for every writer
        o = have.get(key)
        if o is not None and o.source == "set":
            continue
        if o is None:
            first = todo[key][0]
            o = m.Runout(machine_id=first["machine_id"], point_id=key[0], channel=key[1], order_n=key[2], re=0.0,
                         im=0.0, speed_rpm=0.0, n=0, source="learned")
            session.add(o)
        for r in sorted(todo[key], key=lambda r: r["t_ns"]):
            o.n += 1
            w = 1.0 / min(o.n, cap)
            o.re += w * (r["re"] - o.re)
            o.im += w * (r["im"] - o.im)
            o.speed_rpm = (o.speed_rpm or 0.0) + w * (r["speed_rpm"] - (o.speed_rpm or 0.0))
        o.updated_at = now
    session.flush()
    return len(todo)


def learn_runouts(session: Session, machine_id: int, band: tuple[float, float] = SLOW_ROLL_RPM,
                  cap: int = RUNOUT_CAP) -> int:
    """Learn the machine's runout again from every stored slow-roll vector (oldest first), as the
    worker would have; vectors an engineer set are kept. Returns the number of vectors learned."""
    session.execute(delete(m.Runout).where(m.Runout.machine_id == machine_id, m.Runout.source == "learned"))
    q = (select(WO.machine_id, WO.point_id, WO.channel, WO.order_n, WO.t_ns, WO.speed_rpm, WO.ok, WO.re, WO.im)
         .where(WO.machine_id == machine_id, WO.ok.is_(True), WO.speed_rpm >= band[0], WO.speed_rpm <= band[1])
         .order_by(WO.t_ns, WO.id))
    return learn_from_rows(session, [dict(r._mapping) for r in session.execute(q)], band, cap)


def _runout_out(o: m.Runout, point: str) -> RunoutOut:
    return RunoutOut(point=point, point_id=o.point_id, channel=o.channel, order=o.order_n, re_m=o.re, im_m=o.im,
                     amp_m=math.hypot(o.re, o.im), phase_deg=_deg(_lag(o.re, o.im)), speed_rpm=o.speed_rpm, n=o.n,
                     source=o.source, set_by=o.set_by, updated_at=o.updated_at)


def get_runouts(session: Session, machine_id: int, band: tuple[float, float] = SLOW_ROLL_RPM) -> RunoutList:
    """The machine's runout vectors, by point, channel and order."""
    q = (select(m.Runout, m.Point.name).join(m.Point, m.Point.id == m.Runout.point_id)
         .where(m.Runout.machine_id == machine_id).order_by(m.Point.name, m.Runout.channel, m.Runout.order_n))
    return RunoutList(machine_id=machine_id, slow_roll_rpm=band,
                      items=[_runout_out(o, name) for o, name in session.execute(q)])


def set_runouts(session: Session, machine_id: int, items: Sequence[RunoutItemIn], user: str) -> RunoutList:
    """Set (or hand back to learning, ``learn=True``) runout vectors of a machine's points.
    Raises LookupError naming a point the machine does not have; nothing is changed then."""
    points = dict(session.execute(select(m.Point.name, m.Point.id).where(m.Point.machine_id == machine_id)).all())
    unknown = sorted({it.point for it in items} - set(points))
    if unknown:
        raise LookupError(f"machine {machine_id} has no point {', '.join(map(repr, unknown))} "
                          f"(its points: {', '.join(sorted(points)) or 'none'})")
    now = datetime.now(UTC)
    for it in items:
        pid = points[it.point]
        o = session.scalars(select(m.Runout).where(m.Runout.point_id == pid, m.Runout.channel == it.channel,
                                                   m.Runout.order_n == it.order)).one_or_none()
        if it.learn:
            if o is not None:
                session.delete(o)
            continue
        assert it.amp_m is not None and it.phase_deg is not None  # the model's validator
        h = it.amp_m * np.exp(-1j * math.radians(it.phase_deg))  # phase lag: H = amp exp(-j phase)
        if o is None:
            o = m.Runout(machine_id=machine_id, point_id=pid, channel=it.channel, order_n=it.order, re=0.0, im=0.0)
            session.add(o)
        o.re, o.im, o.n, o.speed_rpm = float(h.real), float(h.imag), 0, None
        o.source, o.set_by, o.updated_at = "set", user, now
    session.flush()
    return get_runouts(session, machine_id)


def runout_vectors(session: Session, point_id: int) -> dict[tuple[str, int], complex]:
    """(channel, order) -> runout vector [m] of one point."""
    q = select(m.Runout.channel, m.Runout.order_n, m.Runout.re, m.Runout.im).where(m.Runout.point_id == point_id)
    return {(c, k): complex(re, im) for c, k, re, im in session.execute(q)}


def _vector(re: float, im: float) -> RunoutVector:
    return RunoutVector(re_m=re, im_m=im, amp_m=math.hypot(re, im), phase_deg=_deg(_lag(re, im)))


def bode_series(session: Session, run_id: int, point: str | None = None, channel: str = "x", order: int = 1,
                compensate: bool = False, ok_only: bool = True) -> BodeSeries:
    """The order-``order`` vectors of ``channel`` at ``point`` over run ``run_id``, by time.

    ``point`` None: the run's first point by name. ``compensate``: the point's runout vector is
    subtracted (none known: nothing is, and ``runout`` is null). ``ok_only``: quality-flagged
    windows are left out. Raises LookupError naming what is missing (run, point, vectors)."""
    run = session.get(m.Run, run_id)
    if run is None:
        raise LookupError(f"run {run_id} not found")
    pts = dict(session.execute(
        select(m.Point.name, m.Point.id).where(m.Point.id.in_(select(WO.point_id).where(WO.run_id == run_id)))).all())
    if not pts:
        raise LookupError(f"run {run_id} has no order vectors (its windows had no angle channel)")
    name = point if point is not None else min(pts)
    if name not in pts:
        raise LookupError(f"run {run_id} has no order vectors at point {name!r} (its points: {', '.join(sorted(pts))})")
    pid = pts[name]
    q = (select(WO.t_ns, WO.window_id, WO.speed_rpm, WO.re, WO.im, WO.amp_sd, WO.ok)
         .where(WO.run_id == run_id, WO.point_id == pid, WO.channel == channel, WO.order_n == order)
         .order_by(WO.t_ns, WO.window_id))
    if ok_only:
        q = q.where(WO.ok.is_(True))
    rows = session.execute(q).all()
    if not rows:
        have = session.execute(select(WO.channel, WO.order_n).distinct()
                               .where(WO.run_id == run_id, WO.point_id == pid)).all()
        raise LookupError(f"run {run_id} has no {'OK ' if ok_only else ''}order-{order} vectors of channel "
                          f"{channel!r} at point {name!r} (it has: "
                          f"{', '.join(f'{c} {k}X' for c, k in sorted(have)) or 'none'})")
    r0 = runout_vectors(session, pid).get((channel, order)) if compensate else None
    off = r0 if r0 is not None else 0j
    out = []
    for t, wid, rpm, re, im, amp_sd, ok in rows:
        h = complex(re, im) - off
        # the phase sd is sd / |H|: recomputed, since subtracting the runout changes |H|
        ph_sd = math.degrees(min(amp_sd / abs(h), math.pi)) if amp_sd is not None and abs(h) > 0 else None
        out.append(BodePoint(t_ns=t, window_id=wid, speed_rpm=rpm, amp_m=abs(h), phase_deg=_deg(_lag(h.real, h.imag)),
                             re_m=h.real, im_m=h.imag, amp_sd_m=amp_sd, phase_sd_deg=ph_sd, ok=ok))
    return BodeSeries(run_id=run_id, point=name, channel=channel, order=order, compensated=r0 is not None,
                      runout=_vector(r0.real, r0.imag) if r0 is not None else None, points=out)


def orbit(session: Session, window_id: int, order: int = 1, compensate: bool = False,
          n: int = ORBIT_POINTS) -> Orbit:
    """The order-filtered orbit of a window: ``x(theta) = Re(H_x exp(j k theta))`` (and y) at
    ``n`` angles over one turn from the keyphasor. Raises LookupError naming what is missing."""
    win = session.get(m.Window, window_id)
    if win is None:
        raise LookupError(f"window {window_id} not found")
    vec = {c: complex(re, im) for c, re, im in session.execute(
        select(WO.channel, WO.re, WO.im).where(WO.window_id == window_id, WO.order_n == order))}
    missing = [c for c in ("x", "y") if c not in vec]
    if missing:
        why = "no angle channel or fewer than 2 turns" if not vec else f"it has {', '.join(sorted(vec))} only"
        raise LookupError(f"window {window_id} has no order-{order} vector of channel {', '.join(missing)} ({why})")
    compensated = False
    if compensate:
        r0 = runout_vectors(session, win.point_id)
        for c in ("x", "y"):
            if (c, order) in r0:
                vec[c] -= r0[(c, order)]
                compensated = True
    theta = 2 * np.pi * np.arange(n) / n
    turn = np.exp(1j * order * theta)
    return Orbit(window_id=window_id, t0_ns=win.t0_ns, speed_rpm=win.speed_rpm, order=order, compensated=compensated,
                 x_m=np.real(vec["x"] * turn).tolist(), y_m=np.real(vec["y"] * turn).tolist(), key_index=0)


def count_orders(session: Session, window_id: int | None = None) -> int:
    """Number of stored order rows (of one window); for tests and the CLI."""
    q = select(func.count()).select_from(WO)
    if window_id is not None:
        q = q.where(WO.window_id == window_id)
    return int(session.execute(q).scalar_one())
