"""The hourly rollup ``pole_hourly``: per (machine, point, channel, mode, ok, UTC hour) the count,
sums, sums of squares, minima and maxima of f [Hz] and zeta [-], and the last pole time.

Ingest adds the increments of new poles (:func:`hourly_values`, upserted by the writers);
:func:`rebuild_hourly` recomputes hours from the poles after a load around the ingest path. The
readers (:mod:`service.store.aggregates`) take whole hours from here and partial hours from the poles.
"""
from __future__ import annotations

from datetime import datetime

from sqlalchemy import case, func, literal_column, select
from sqlalchemy.orm import Session

from service.store import models as m
from service.store.times import to_ns

HOUR_NS = 3_600_000_000_000


def hour_span(t_from: int, t_to: int | None) -> tuple[int, int | None]:
    """Whole UTC hours inside [t_from, t_to): [first hour, end hour) (end None: unbounded)."""
    h0 = -(-t_from // HOUR_NS)
    h1 = None if t_to is None else t_to // HOUR_NS
    return h0, h1


def hourly_values(rows: list[dict]) -> list[dict]:
    """The ``pole_hourly`` increments of new pole rows, keys sorted so concurrent writers lock in
    one order."""
    agg: dict[tuple, list] = {}
    for r in rows:
        key = (r["machine_id"], r["t_ns"] // HOUR_NS, r["point_id"], r["channel"], r["mode"], bool(r["ok"]))
        f, z, t = r["f_hz"], r["zeta"], r["t_ns"]
        a = agg.get(key)
        if a is None:
            agg[key] = [1, f, f * f, f, f, z, z * z, z, z, t]
        else:
            a[0] += 1
            a[1] += f
            a[2] += f * f
            a[3], a[4] = min(a[3], f), max(a[4], f)
            a[5] += z
            a[6] += z * z
            a[7], a[8] = min(a[7], z), max(a[8], z)
            a[9] = max(a[9], t)
    return [dict(machine_id=k[0], hour=k[1], point_id=k[2], channel=k[3], mode=k[4], ok=k[5], n=a[0], f_sum=a[1],
                 f_sq=a[2], f_min=a[3], f_max=a[4], zeta_sum=a[5], zeta_sq=a[6], zeta_min=a[7], zeta_max=a[8],
                 t_max_ns=a[9]) for k, a in sorted(agg.items())]


def hourly_upsert(ins):
    """The ON CONFLICT clause that adds increments to existing rollup rows."""
    ex, H = ins.excluded, m.PoleHourly
    return ins.on_conflict_do_update(
        index_elements=["machine_id", "hour", "point_id", "channel", "mode", "ok"],
        set_={
            "n": H.n + ex.n, "f_sum": H.f_sum + ex.f_sum, "f_sq": H.f_sq + ex.f_sq,
            "f_min": case((ex.f_min < H.f_min, ex.f_min), else_=H.f_min),
            "f_max": case((ex.f_max > H.f_max, ex.f_max), else_=H.f_max),
            "zeta_sum": H.zeta_sum + ex.zeta_sum, "zeta_sq": H.zeta_sq + ex.zeta_sq,
            "zeta_min": case((ex.zeta_min < H.zeta_min, ex.zeta_min), else_=H.zeta_min),
            "zeta_max": case((ex.zeta_max > H.zeta_max, ex.zeta_max), else_=H.zeta_max),
            "t_max_ns": case((ex.t_max_ns > H.t_max_ns, ex.t_max_ns), else_=H.t_max_ns),
        })


def rebuild_hourly(session: Session, *, t_from: datetime | int | None = None, t_to: datetime | int | None = None) -> int:
    """Recompute ``pole_hourly`` from the poles for the hours overlapping [t_from, t_to) (all when
    unbounded); the number of rollup rows written. For poles loaded around the ingest path (a
    bulk COPY, a repair); ingest through ``save_window(s)`` keeps the rollup current by itself."""
    lo, hi = to_ns(t_from), to_ns(t_to)
    h_lo = None if lo is None else lo // HOUR_NS
    h_hi = None if hi is None else -(-hi // HOUR_NS)
    H, P = m.PoleHourly, m.Pole
    d = H.__table__.delete()
    if h_lo is not None:
        d = d.where(H.hour >= h_lo)
    if h_hi is not None:
        d = d.where(H.hour < h_hi)
    session.execute(d)
    hour = P.t_ns.op("/")(literal_column(str(HOUR_NS))).label("hour")  # BIGINT division on both backends
    q = select(P.machine_id, hour, P.point_id, P.channel, P.mode, P.ok, func.count(), func.sum(P.f_hz),
               func.sum(P.f_hz * P.f_hz), func.min(P.f_hz), func.max(P.f_hz), func.sum(P.zeta),
               func.sum(P.zeta * P.zeta), func.min(P.zeta), func.max(P.zeta), func.max(P.t_ns))
    if h_lo is not None:
        q = q.where(P.t_ns >= h_lo * HOUR_NS)
    if h_hi is not None:
        q = q.where(P.t_ns < h_hi * HOUR_NS)
    q = q.group_by(P.machine_id, hour, P.point_id, P.channel, P.mode, P.ok)
    cols = ["machine_id", "hour", "point_id", "channel", "mode", "ok", "n", "f_sum", "f_sq", "f_min", "f_max",
            "zeta_sum", "zeta_sq", "zeta_min", "zeta_max", "t_max_ns"]
    session.execute(H.__table__.insert().from_select(cols, q))
    n = select(func.count()).select_from(H)
    if h_lo is not None:
        n = n.where(H.hour >= h_lo)
    if h_hi is not None:
        n = n.where(H.hour < h_hi)
    return session.execute(n).scalar_one()
