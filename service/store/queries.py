"""The store's pole readers: one filter (:class:`PoleFilter`) and keyset pages of raw poles
(:func:`pole_page`) or of time-bucket means (:func:`bucket_page`). The API's routers, the
dashboard and the benches all read poles through these; the aggregates over the hourly rollup
are in :mod:`service.store.aggregates`.

Pages are ordered by (t_ns, id) and read in that order from the (machine_id, t_ns, id) or (t_ns, id)
index, stopping after the page (migrations 0005, 0006). Names (point, machine, site, type) are
looked up for the page's rows after it is read, so a page joins nothing unless a filter names a
site, a machine type or points.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import and_, case, func, or_, select
from sqlalchemy.orm import Session

from service.store import models as m
from service.store.machines import machine_names
from service.store.paging import (
    check_limit,
    decode_bucket_cursor,
    decode_cursor,
    encode_bucket_cursor,
    encode_cursor,
)
from service.store.records import BucketRecord, PolePage, PoleRecord
from service.store.times import ns_to_datetime, to_ns

Time = datetime | int | None


@dataclass
class PoleFilter:
    """Which poles: every field left at its default does not filter. Times are aware datetimes or
    UTC ns, ``t_to`` exclusive; ranges inclusive. Empty ``points`` / ``channels`` / ``modes`` do not
    filter; an empty ``machine_ids`` matches nothing."""

    machine_ids: Sequence[int] | None = None
    site: str | None = None
    machine_type: str | None = None
    point_ids: Sequence[int] | None = None
    points: Sequence[str] | None = None  # point names
    channels: Sequence[str] | None = None
    modes: Sequence[int] | None = None
    t_from: Time = None
    t_to: Time = None
    rpm_min: float | None = None
    rpm_max: float | None = None
    f_min_hz: float | None = None
    f_max_hz: float | None = None
    zeta_min: float | None = None
    zeta_max: float | None = None
    ok_only: bool = False

    def key_where(self, table) -> list:
        """Conditions on the columns the poles and the hourly rollup share (machine, point,
        channel, mode, ok): the same SQL for ``m.Pole`` and ``m.PoleHourly``."""
        c = []
        if self.machine_ids is not None:
            ids = list(self.machine_ids)
            c.append(table.machine_id == ids[0] if len(ids) == 1 else table.machine_id.in_(ids))
        if self.site is not None or self.machine_type is not None:
            q = select(m.Machine.id)
            if self.site is not None:
                q = q.join(m.Site).where(m.Site.name == self.site)
            if self.machine_type is not None:
                q = q.where(m.Machine.type == self.machine_type)
            c.append(table.machine_id.in_(q))
        if self.point_ids is not None:
            c.append(table.point_id.in_(list(self.point_ids)))
        if self.points:
            c.append(table.point_id.in_(select(m.Point.id).where(m.Point.name.in_(list(self.points)))))
        if self.channels:
            c.append(table.channel.in_(list(self.channels)))
        if self.modes:
            modes = list(self.modes)
            c.append(table.mode == modes[0] if len(modes) == 1 else table.mode.in_(modes))
        if self.ok_only:
            c.append(table.ok.is_(True))
        return c

    def value_where(self) -> list:
        """Conditions on per-pole values (speed, f, zeta): what the hourly rollup cannot answer."""
        P, c = m.Pole, []
        for col, lo, hi in ((P.speed_rpm, self.rpm_min, self.rpm_max), (P.f_hz, self.f_min_hz, self.f_max_hz),
                            (P.zeta, self.zeta_min, self.zeta_max)):
            if lo is not None:
                c.append(col >= lo)
            if hi is not None:
                c.append(col <= hi)
        return c

    @property
    def by_value(self) -> bool:
        """True when a filter is on per-pole values (the rollup's keys do not cover it)."""
        return any(v is not None for v in (self.rpm_min, self.rpm_max, self.f_min_hz, self.f_max_hz,
                                           self.zeta_min, self.zeta_max))

    def span(self) -> tuple[int | None, int | None]:
        """(t_from, t_to) as UTC ns; ValueError when t_from > t_to or a range is upside down."""
        lo, hi = to_ns(self.t_from), to_ns(self.t_to)
        for name, a, b in (("time", lo, hi), ("speed", self.rpm_min, self.rpm_max), ("f", self.f_min_hz, self.f_max_hz),
                           ("zeta", self.zeta_min, self.zeta_max)):
            if a is not None and b is not None and a > b:
                raise ValueError(f"{name}: lower bound {a} is above upper bound {b}")
        return lo, hi

    def pole_where(self, span: tuple[int | None, int | None] | None = None) -> list:
        """Every condition on the poles, time bounded by ``span`` = [lo, hi) UTC ns (default: the
        filter's own; None in it: unbounded on that side)."""
        lo, hi = self.span() if span is None else span
        c = self.key_where(m.Pole) + self.value_where()
        if lo is not None:
            c.append(m.Pole.t_ns >= lo)
        if hi is not None:
            c.append(m.Pole.t_ns < hi)
        return c


P = m.Pole
_COLS = (P.id, P.window_id, P.machine_id, P.point_id, P.t_ns, P.speed_rpm, P.ok, P.channel, P.mode, P.f_hz, P.zeta,
         P.re, P.im, P.f_sd, P.zeta_sd, P.harmonic, P.cov_z_rr, P.cov_z_ri, P.cov_z_ii, P.cov_fz_ff, P.cov_fz_fz,
         P.cov_fz_zz)


def _point_names(session: Session, ids: set[int]) -> dict[int, str]:
    if not ids:
        return {}
    return dict(session.execute(select(m.Point.id, m.Point.name).where(m.Point.id.in_(ids))).all())


def pole_page(session: Session, f: PoleFilter, *, limit: int = 1000, cursor: str | None = None) -> PolePage:
    """One keyset page of the poles matching ``f``, oldest first (items: :class:`PoleRecord`)."""
    limit = check_limit(limit)
    q = select(*_COLS).where(*f.pole_where())
    if cursor is not None:
        ct, cid = decode_cursor(cursor)
        # the plain t_ns bound lets both backends start the index scan at the cursor
        q = q.where(P.t_ns >= ct, or_(P.t_ns > ct, and_(P.t_ns == ct, P.id > cid)))
    rows = session.execute(q.order_by(P.t_ns, P.id).limit(limit + 1)).all()
    more = len(rows) > limit
    rows = rows[:limit]
    points = _point_names(session, {r[3] for r in rows})
    machines = machine_names(session, {r[2] for r in rows})
    times: dict[int, datetime] = {}
    items = []
    for (i, wid, mid, pid, t_ns, rpm, ok, ch, mode, f_hz, zeta, re, im, f_sd, z_sd, harm, rr, ri, ii, ff, fz,
         zz) in rows:
        t = times.get(t_ns)
        if t is None:
            t = times[t_ns] = ns_to_datetime(t_ns)
        site, machine, mtype = machines.get(mid, ("", "", None))
        items.append(PoleRecord(i, mid, pid, points.get(pid, ""), wid, t_ns, t, rpm, ok, ch, mode, f_hz, zeta, re, im,
                                f_sd, z_sd, harm, [[rr, ri], [ri, ii]], [[ff, fz], [fz, zz]], site, machine, mtype))
    return PolePage(items=items, next_cursor=encode_cursor(rows[-1].t_ns, rows[-1].id) if more else None)


def bucket_page(session: Session, f: PoleFilter, *, bucket_s: float, limit: int = 1000,
                cursor: str | None = None) -> PolePage:
    """Downsampled rows (items: :class:`BucketRecord`): mean f, zeta, their sds and speed per
    (machine, point, channel, mode) and time bucket ``floor(t_ns / width)``, width = ``bucket_s``.

    Rows come in (bucket, machine, point name, channel, mode) order and a page holds whole buckets
    only, so the cursor continues exactly; ValueError when one bucket holds more than ``limit``
    series. The columns (sds, speed, harmonic, ok) are not in the hourly rollup: this reads poles."""
    limit = check_limit(limit)
    width = int(round(bucket_s * 1e9))
    if width <= 0:
        raise ValueError(f"bucket_s must be positive, got {bucket_s}")
    # t_ns >= 0, so integer division is the floor on every backend.
    bucket = P.t_ns // width
    b = bucket.label("bucket")
    q = (select(b, P.machine_id, m.Point.name, P.channel, P.mode, func.min(P.t_ns), func.avg(P.f_hz),
                func.avg(P.zeta), func.avg(P.f_sd), func.avg(P.zeta_sd), func.avg(P.speed_rpm), func.max(P.harmonic),
                func.min(case((P.ok, 1), else_=0)), func.count())
         .join(m.Point, m.Point.id == P.point_id).where(*f.pole_where()))
    if cursor is not None:
        q = q.where(bucket > decode_bucket_cursor(cursor))
    q = q.group_by(b, P.machine_id, m.Point.name, P.channel, P.mode)
    rows = session.execute(q.order_by(b, P.machine_id, m.Point.name, P.channel, P.mode).limit(limit + 1)).all()
    nxt = None
    if len(rows) > limit:
        cut = rows[limit][0]  # a page holds whole buckets: drop the bucket the limit cut through
        rows = [r for r in rows[:limit] if r[0] != cut]
        if not rows:
            raise ValueError(f"one {bucket_s} s bucket holds more than {limit} series: raise limit, "
                             "narrow the query or use a smaller bucket")
        nxt = encode_bucket_cursor(rows[-1][0])
    machines = machine_names(session, {r[1] for r in rows})
    items = []
    for bk, mid, point, ch, mode, t_ns, f_hz, zeta, f_sd, z_sd, rpm, harm, ok, n in rows:
        site, machine, mtype = machines.get(mid, ("", "", None))
        items.append(BucketRecord(bk, t_ns, ns_to_datetime(t_ns), mid, site, machine, mtype, point, ch, mode, f_hz,
                                  zeta, f_sd, z_sd, rpm, harm, bool(ok), n))
    return PolePage(items=items, next_cursor=nxt)


def pole_history(
    session: Session, machine_id: int, *, t_from: Time = None, t_to: Time = None, rpm_min: float | None = None,
    rpm_max: float | None = None, mode: int | None = None, point_id: int | None = None, channel: str | None = None,
    ok_only: bool = False, limit: int = 1000, cursor: str | None = None,
) -> PolePage:
    """:func:`pole_page` of one machine, by keywords."""
    return pole_page(session, PoleFilter(
        machine_ids=[machine_id], t_from=t_from, t_to=t_to, rpm_min=rpm_min, rpm_max=rpm_max,
        modes=None if mode is None else [mode], point_ids=None if point_id is None else [point_id],
        channels=None if channel is None else [channel], ok_only=ok_only), limit=limit, cursor=cursor)


def fleet_poles(
    session: Session, *, t_from: datetime | int, t_to: Time = None, mode: int | None = None,
    site: str | None = None, ok_only: bool = False, limit: int = 1000, cursor: str | None = None,
) -> PolePage:
    """:func:`pole_page` of every machine in [t_from, t_to), by keywords."""
    if t_from is None:
        raise ValueError("fleet_poles needs t_from: a fleet-wide query must be bounded in time")
    return pole_page(session, PoleFilter(t_from=t_from, t_to=t_to, modes=None if mode is None else [mode], site=site,
                                         ok_only=ok_only), limit=limit, cursor=cursor)


def newest_poles(session: Session, machine_id: int, *, limit: int, include_harmonics: bool = False,
                 page: int = 5000) -> list[PoleRecord]:
    """About the newest ``limit`` poles of one machine, oldest first (poles locked to a harmonic of
    the running speed left out unless ``include_harmonics``): the time of the ``limit``-th newest is
    found by one index scan from the end, then pages are read forward from it."""
    newest = select(P.t_ns).where(P.machine_id == machine_id)
    if not include_harmonics:
        newest = newest.where(P.harmonic == 0)
    t_cut = session.scalar(newest.order_by(P.t_ns.desc()).offset(limit - 1).limit(1))
    poles: list[PoleRecord] = []
    cursor = None
    while True:
        got = pole_history(session, machine_id, t_from=t_cut, limit=page, cursor=cursor)
        poles.extend(p for p in got.items if include_harmonics or not p.harmonic)
        cursor = got.next_cursor
        if cursor is None or len(poles) >= limit:
            break
    return poles[-limit:]
