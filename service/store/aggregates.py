"""Aggregates over many poles, served from the hourly rollup ``pole_hourly`` where its keys
(machine, point, channel, mode, ok, UTC hour) cover the request, and from the poles otherwise:

* :func:`fleet_aggregates`: per machine and mode over a time range (the API's ``/fleet/aggregates``);
  whole hours from the rollup, the partial hours at either end from the poles. A filter on
  per-pole values (speed, f, zeta ranges) is not in the rollup's keys: then every pole is read.
* :func:`pole_trend`: one machine, bucketed; the rollup when every bucket is made of whole hours.
* :func:`machines_zeta_below`: the rollup's ``zeta_min`` names the candidate hours, only those are read.

Results equal aggregating the poles (the rollup holds exact sums, minima and maxima;
tests/store/test_rollup.py, SQLite and PostgreSQL).
"""
from __future__ import annotations

from datetime import datetime

from sqlalchemy import and_, func, literal_column, or_, select, text
from sqlalchemy.orm import Session

from service.store import models as m
from service.store.machines import machine_names
from service.store.queries import PoleFilter
from service.store.records import FleetRow, TrendRow, ZetaBelowRow
from service.store.rollup import HOUR_NS, hour_span
from service.store.times import to_ns

H, P = m.PoleHourly, m.Pole


def _merge(acc: dict, key, n, f_sum, f_min, f_max, z_sum, z_min, z_max, t_max) -> None:
    """Add one partial aggregate [n, sum f, min f, max f, sum zeta, min zeta, max zeta, max t] to ``acc[key]``."""
    a = acc.get(key)
    if a is None:
        acc[key] = [n, f_sum, f_min, f_max, z_sum, z_min, z_max, t_max]
    else:
        a[0] += n
        a[1] += f_sum
        a[2], a[3] = min(a[2], f_min), max(a[3], f_max)
        a[4] += z_sum
        a[5], a[6] = min(a[5], z_min), max(a[6], z_max)
        a[7] = max(a[7], t_max)


_RAW = (func.count(), func.sum(P.f_hz), func.min(P.f_hz), func.max(P.f_hz), func.sum(P.zeta), func.min(P.zeta),
        func.max(P.zeta), func.max(P.t_ns))
_ROLLED = (func.sum(H.n), func.sum(H.f_sum), func.min(H.f_min), func.max(H.f_max), func.sum(H.zeta_sum),
           func.min(H.zeta_min), func.max(H.zeta_max), func.max(H.t_max_ns))


def fleet_aggregates(session: Session, f: PoleFilter, *, use_rollup: bool = True) -> list[FleetRow]:
    """Per machine and mode with poles matching ``f`` (``f.t_from`` required): count, mean/min/max
    f [Hz] and zeta [-], first and last pole time, ordered by site, machine, mode.

    ``use_rollup=False`` aggregates every pole (the reference the rollup path is tested against)."""
    t_from, t_to = f.span()
    if t_from is None:
        raise ValueError("fleet aggregates need t_from: a fleet-wide query must be bounded in time")
    if t_to is not None and t_to <= t_from:
        return []
    acc: dict[tuple[int, int], list] = {}
    first: dict[tuple[int, int], int] = {}  # first pole time [ns]
    spans: list[tuple[int, int | None]] = [(t_from, t_to)]
    h0, h1 = hour_span(t_from, t_to)
    if use_rollup and not f.by_value and (h1 is None or h1 > h0):
        # The rollup keeps no first time: each group's first matching pole from t_from on, one
        # ordered index probe per group that stops at it (a correlated LIMIT 1 on (machine, t)).
        t_first = (select(P.t_ns).where(*f.pole_where((t_from, t_to)), P.machine_id == H.machine_id,
                                        P.mode == H.mode)
                   .order_by(P.t_ns).limit(1).correlate(H).scalar_subquery())
        q = select(H.machine_id, H.mode, *_ROLLED, t_first).where(*f.key_where(H), H.hour >= h0)
        if h1 is not None:
            q = q.where(H.hour < h1)
        for r in session.execute(q.group_by(H.machine_id, H.mode)):
            _merge(acc, (r[0], r[1]), int(r[2]), *r[3:10])
            first[(r[0], r[1])] = r[10]
        spans = [(t_from, h0 * HOUR_NS)] + ([] if h1 is None else [(h1 * HOUR_NS, t_to)])
    in_rollup = set(first)
    for lo, hi in spans:
        if hi is not None and hi <= lo:
            continue
        q = select(P.machine_id, P.mode, *_RAW, func.min(P.t_ns)).where(*f.pole_where((lo, hi)))
        for r in session.execute(q.group_by(P.machine_id, P.mode)):
            key = (r[0], r[1])
            _merge(acc, key, *r[2:10])
            if key not in in_rollup:
                first[key] = min(first.get(key, r[10]), r[10])
    names = machine_names(session, {k[0] for k in acc})
    out = [FleetRow(machine_id=k[0], site=names[k[0]][0], machine=names[k[0]][1], machine_type=names[k[0]][2],
                    mode=k[1], n=a[0], f_hz_mean=a[1] / a[0], f_hz_min=a[2], f_hz_max=a[3], zeta_mean=a[4] / a[0],
                    zeta_min=a[5], zeta_max=a[6], first_t_ns=first[k], last_t_ns=a[7])
           for k, a in acc.items()]
    return sorted(out, key=lambda x: (x.site, x.machine, x.mode))


def pole_trend(
    session: Session, machine_id: int, *, t_from: datetime | int, t_to: datetime | int, bucket_s: float = 3600.0,
    mode: int | None = None, ok_only: bool = True,
) -> list[TrendRow]:
    """Poles of one machine in [t_from, t_to) aggregated into buckets of ``bucket_s`` seconds
    (bucket k starts at t_from + k bucket_s): count, mean/min/max f [Hz], mean/min zeta.

    When every bucket is made of whole UTC hours (t_from on an hour, bucket_s a multiple of
    3600 s) the whole hours come from the ``pole_hourly`` rollup and only a partial last hour from
    the poles; otherwise every pole in range is aggregated. Both give the same numbers."""
    lo_ns, hi_ns = to_ns(t_from), to_ns(t_to)
    if lo_ns is None or hi_ns is None or hi_ns <= lo_ns:
        raise ValueError(f"pole_trend needs t_from < t_to, got {lo_ns}, {hi_ns}")
    width = int(round(bucket_s * 1e9))
    if width <= 0 or (hi_ns - lo_ns) // width > 100_000:
        raise ValueError(f"bucket_s={bucket_s} gives too many buckets (at most 100000)")
    acc: dict[tuple, list] = {}
    raw_from = lo_ns
    if lo_ns % HOUR_NS == 0 and width % HOUR_NS == 0:
        h0, h1 = hour_span(lo_ns, hi_ns)
        if h1 > h0:
            q = (select(H.point_id, H.channel, H.mode, H.hour, H.n, H.f_sum, H.f_min, H.f_max, H.zeta_sum,
                        H.zeta_min, H.zeta_max, H.t_max_ns).where(H.machine_id == machine_id, H.hour >= h0, H.hour < h1))
            if mode is not None:
                q = q.where(H.mode == mode)
            if ok_only:
                q = q.where(H.ok.is_(True))
            for r in session.execute(q):
                _merge(acc, (r[0], r[1], r[2], (r[3] * HOUR_NS - lo_ns) // width), *r[4:])
            raw_from = h1 * HOUR_NS
    if raw_from < hi_ns:
        for r in _raw_trend(session, machine_id, raw_from, hi_ns, lo_ns, width, mode, ok_only):
            _merge(acc, (r[0], r[1], r[2], int(r[3])), *r[4:])
    return [TrendRow(point_id=k[0], channel=k[1], mode=k[2], t_ns=lo_ns + k[3] * width, n=a[0], f_hz_mean=a[1] / a[0],
                     f_hz_min=a[2], f_hz_max=a[3], zeta_mean=a[4] / a[0], zeta_min=a[5])
            for k, a in sorted(acc.items())]


def _raw_trend(session: Session, machine_id: int, lo: int, hi: int, t_from: int, width: int, mode: int | None,
               ok_only: bool) -> list:
    """(point, channel, mode, bucket, n, sum f, min f, max f, sum zeta, min zeta, max zeta, max t)
    of the poles in [lo, hi), bucket k = (t - t_from) // width."""
    # Integer division of BIGINTs on both backends; the integers are inlined so SELECT and GROUP BY
    # carry the same expression (PostgreSQL cannot match two separate bound parameters).
    bucket = (P.t_ns - literal_column(str(int(t_from)))).self_group().op("/")(literal_column(str(width)))
    pg = session.get_bind().dialect.name == "postgresql"
    if pg:
        # The planner cannot count the buckets of an expression and sorts ~10^5 rows (a machine's
        # week) to group them; there are only hundreds of groups, so hash them (measured 217 -> 127 ms).
        session.execute(text("SET LOCAL enable_sort = off"))
    q = (select(P.point_id, P.channel, P.mode, bucket.label("b"), *_RAW)
         .where(P.machine_id == machine_id, P.t_ns >= lo, P.t_ns < hi)
         .group_by(P.point_id, P.channel, P.mode, bucket))
    if mode is not None:
        q = q.where(P.mode == mode)
    if ok_only:
        q = q.where(P.ok.is_(True))
    try:
        return session.execute(q).all()
    finally:
        if pg:
            session.execute(text("SET LOCAL enable_sort = on"))


def machines_zeta_below(
    session: Session, *, zeta_max: float = 0.02, mode: int = 1, t_from: datetime | int,
    t_to: datetime | int | None = None, ok_only: bool = True,
) -> list[ZetaBelowRow]:
    """Machines with a pole of ``mode`` whose damping ratio fell below ``zeta_max`` in [t_from, t_to):
    lowest zeta, how many poles were below, first and last time below [UTC ns], lowest first.

    The hourly rollup's ``zeta_min`` names the (machine, point, hour)s that can hold such a pole;
    only those hours of the poles are read (through the (machine, point, t) index)."""
    lo_ns, hi_ns = to_ns(t_from), to_ns(t_to)
    if lo_ns is None:
        raise ValueError("machines_zeta_below needs t_from: a fleet-wide query must be bounded in time")
    q = (select(H.machine_id, H.point_id, H.hour).distinct()
         .where(H.mode == mode, H.zeta_min < zeta_max, H.hour >= lo_ns // HOUR_NS))
    if hi_ns is not None:
        q = q.where(H.hour <= (hi_ns - 1) // HOUR_NS)
    if ok_only:
        q = q.where(H.ok.is_(True))
    spans: dict[tuple[int, int], list[list[int]]] = {}  # (machine, point) -> merged [hour0, hour1)
    for mid, pid, h in sorted(session.execute(q).all()):
        sp = spans.setdefault((mid, pid), [])
        if sp and sp[-1][1] == h:
            sp[-1][1] = h + 1
        else:
            sp.append([h, h + 1])
    if not spans:
        return []
    ranges = [and_(P.machine_id == mid, P.point_id == pid, P.t_ns >= max(h0 * HOUR_NS, lo_ns),
                   P.t_ns < (h1 * HOUR_NS if hi_ns is None else min(h1 * HOUR_NS, hi_ns)))
              for (mid, pid), sp in spans.items() for h0, h1 in sp]
    q = (select(P.machine_id, func.min(P.zeta).label("min_zeta"), func.count().label("n"),
                func.min(P.t_ns).label("first"), func.max(P.t_ns).label("last"))
         .where(or_(*ranges), P.mode == mode, P.zeta < zeta_max)
         .group_by(P.machine_id))
    if ok_only:
        q = q.where(P.ok.is_(True))
    rows = session.execute(q).all()
    names = machine_names(session, {r.machine_id for r in rows})
    out = [ZetaBelowRow(machine_id=r.machine_id, site=names[r.machine_id][0], machine=names[r.machine_id][1],
                        mode=mode, min_zeta=r.min_zeta, n=r.n, first_t_ns=r.first, last_t_ns=r.last) for r in rows]
    return sorted(out, key=lambda r: r.min_zeta)
