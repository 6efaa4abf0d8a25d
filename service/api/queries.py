"""Read queries the API needs that the store's repository does not offer (plain functions over its models)."""
from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timezone

from sqlalchemy import and_, case, func, select, tuple_
from sqlalchemy.orm import Session, selectinload

from service.store.models import Alarm, AlarmRule, Machine, ModeTrack, Point, Pole, Site, Window

NS = 1_000_000_000


# Unlike service.store.records (to_ns, ns_to_datetime) these take query-string input: naive times
# are read as UTC, out-of-range ones are clamped, and the microseconds are exact (no float).
def ns_to_dt(t_ns: int) -> datetime:
    return datetime.fromtimestamp(t_ns // NS, timezone.utc).replace(microsecond=(t_ns % NS) // 1000)


def dt_to_ns(t: datetime) -> int:
    if t.tzinfo is None:
        t = t.replace(tzinfo=timezone.utc)  # query strings without an offset are read as UTC
    delta = t - datetime(1970, 1, 1, tzinfo=timezone.utc)
    ns = (delta.days * 86400 + delta.seconds) * NS + delta.microseconds * 1000
    # BIGINT columns: years beyond 2262 (or before 1677) mean "no bound" on that side.
    return max(-(2**63), min(2**63 - 1, ns))


def opt_ns(t: datetime | None) -> int | None:
    return None if t is None else dt_to_ns(t)


def machines(session: Session, site: str | None = None, type_: str | None = None) -> list[Machine]:
    q = select(Machine).join(Site).options(selectinload(Machine.site), selectinload(Machine.points))
    if site is not None:
        q = q.where(Site.name == site)
    if type_ is not None:
        q = q.where(Machine.type == type_)
    return list(session.scalars(q.order_by(Site.name, Machine.name)))


def machine(session: Session, machine_id: int) -> Machine | None:
    return session.scalar(
        select(Machine).where(Machine.id == machine_id).options(selectinload(Machine.site), selectinload(Machine.points))
    )


def latest_windows(session: Session, machine_ids: list[int]) -> dict[int, list[tuple[Window, str]]]:
    """Per machine id, the latest stored window (highest seq) of each point, with the point name.

    max(seq) per point is one index probe on the unique (point_id, seq) index, so the cost grows with
    the number of points, not with the history."""
    if not machine_ids:
        return {}
    last_seq = (
        select(func.max(Window.seq)).where(Window.point_id == Point.id).correlate(Point).scalar_subquery()
    )
    rows = session.execute(
        select(Window, Point.name, Point.machine_id)
        .join(Point, Point.id == Window.point_id)
        .where(Point.machine_id.in_(machine_ids), Window.seq == last_seq)
        .order_by(Point.name)
    )
    out: dict[int, list[tuple[Window, str]]] = {}
    for w, pname, mid in rows:
        out.setdefault(mid, []).append((w, pname))
    return out


def latest_modes(session: Session, machine_ids: list[int]) -> dict[int, list[tuple[Pole, str]]]:
    """Per machine id, the latest pole of every (point, channel, mode), with the point name.

    The mode tracks keep each mode's last time, so this is one probe per mode on the
    (machine, point, t) index instead of a scan of the history."""
    if not machine_ids:
        return {}
    rows = session.execute(
        select(Pole, Point.name)
        .join(ModeTrack, and_(ModeTrack.point_id == Pole.point_id, ModeTrack.channel == Pole.channel,
                              ModeTrack.mode == Pole.mode, ModeTrack.last_t_ns == Pole.t_ns))
        .join(Point, Point.id == Pole.point_id)
        .where(Pole.machine_id.in_(machine_ids), ModeTrack.machine_id.in_(machine_ids))
        .order_by(Point.name, Pole.channel, Pole.mode, Pole.id.desc())
    )
    out: dict[int, list[tuple[Pole, str]]] = {}
    seen: set[tuple[int, str, int]] = set()
    for p, pname in rows:
        k = (p.point_id, p.channel, p.mode)
        if k not in seen:  # a replayed window can repeat a time: keep the newest row
            seen.add(k)
            out.setdefault(p.machine_id, []).append((p, pname))
    return out


def machine_alarms(session: Session, machine_ids: list[int]) -> dict[int, list[tuple[Alarm, str, str]]]:
    """Per machine id, its alarms with rule name and point name."""
    if not machine_ids:
        return {}
    rows = session.execute(
        select(Alarm, AlarmRule.name, Point.name)
        .join(AlarmRule, AlarmRule.id == Alarm.rule_id)
        .join(Point, Point.id == Alarm.point_id)
        .where(Alarm.machine_id.in_(machine_ids))
        .order_by(Alarm.id)
    )
    out: dict[int, list[tuple[Alarm, str, str]]] = {}
    for a, rname, pname in rows:
        out.setdefault(a.machine_id, []).append((a, rname, pname))
    return out


@dataclass
class PoleQuery:
    machine_ids: list[int] | None = None
    site: str | None = None
    machine_type: str | None = None
    points: list[str] | None = None
    channels: list[str] | None = None
    modes: list[int] | None = None
    t_from_ns: int | None = None
    t_to_ns: int | None = None
    speed_min_rpm: float | None = None
    speed_max_rpm: float | None = None
    f_min_hz: float | None = None
    f_max_hz: float | None = None
    zeta_min: float | None = None
    zeta_max: float | None = None
    ok_only: bool = False

    def where(self):
        c = []
        if self.machine_ids is not None:
            c.append(Pole.machine_id.in_(self.machine_ids))
        if self.site is not None:
            c.append(Site.name == self.site)
        if self.machine_type is not None:
            c.append(Machine.type == self.machine_type)
        if self.points:
            c.append(Point.name.in_(self.points))
        if self.channels:
            c.append(Pole.channel.in_(self.channels))
        if self.modes:
            c.append(Pole.mode.in_(self.modes))
        if self.t_from_ns is not None:
            c.append(Pole.t_ns >= self.t_from_ns)
        if self.t_to_ns is not None:
            c.append(Pole.t_ns < self.t_to_ns)
        if self.speed_min_rpm is not None:
            c.append(Pole.speed_rpm >= self.speed_min_rpm)
        if self.speed_max_rpm is not None:
            c.append(Pole.speed_rpm <= self.speed_max_rpm)
        if self.f_min_hz is not None:
            c.append(Pole.f_hz >= self.f_min_hz)
        if self.f_max_hz is not None:
            c.append(Pole.f_hz <= self.f_max_hz)
        if self.zeta_min is not None:
            c.append(Pole.zeta >= self.zeta_min)
        if self.zeta_max is not None:
            c.append(Pole.zeta <= self.zeta_max)
        if self.ok_only:
            c.append(Pole.ok.is_(True))
        return c


def _joined(cols, q: PoleQuery):
    return (
        select(*cols)
        .join(Point, Point.id == Pole.point_id)
        .join(Machine, Machine.id == Pole.machine_id)
        .join(Site, Site.id == Machine.site_id)
        .where(*q.where())
    )


POLE_COLUMNS = (Pole, Point.name.label("point"), Site.name.label("site"), Machine.name.label("machine"),
                Machine.type.label("machine_type"))


def pole_rows(session: Session, q: PoleQuery, limit: int, after: tuple[int, int] | None = None):
    """Raw pole rows in (t_ns, id) order, keyset-paginated: rows strictly after ``after``=(t_ns, id)."""
    stmt = _joined(POLE_COLUMNS, q)
    if after is not None:
        stmt = stmt.where(tuple_(Pole.t_ns, Pole.id) > tuple_(*after))
    return list(session.execute(stmt.order_by(Pole.t_ns, Pole.id).limit(limit)))


def pole_buckets(session: Session, q: PoleQuery, bucket_ns: int, limit: int, after_bucket: int | None = None):
    """Downsampled rows: mean f, zeta, speed per (machine, point, channel, mode, time bucket).

    A bucket is floor(t_ns / bucket_ns); rows come in (bucket, machine, point, channel, mode) order
    and a page holds whole buckets only, so ``after_bucket`` continues exactly.
    """
    # t_ns >= 0, so integer division is the floor on every backend.
    bucket = Pole.t_ns // bucket_ns
    b = bucket.label("bucket")
    cols = (
        b,
        Pole.machine_id, Site.name.label("site"), Machine.name.label("machine"), Machine.type.label("machine_type"),
        Point.name.label("point"), Pole.channel, Pole.mode,
        func.min(Pole.t_ns).label("t_ns"),
        func.avg(Pole.f_hz).label("f_hz"), func.avg(Pole.zeta).label("zeta"),
        func.avg(Pole.f_sd).label("f_sd"), func.avg(Pole.zeta_sd).label("zeta_sd"),
        func.avg(Pole.speed_rpm).label("speed_rpm"), func.max(Pole.harmonic).label("harmonic"),
        func.min(case((Pole.ok, 1), else_=0)).label("ok"), func.count().label("n"),
    )
    stmt = _joined(cols, q)
    if after_bucket is not None:
        stmt = stmt.where(bucket > after_bucket)
    stmt = stmt.group_by(b, Pole.machine_id, Site.name, Machine.name, Machine.type, Point.name, Pole.channel, Pole.mode)
    return list(session.execute(stmt.order_by(b, Pole.machine_id, Point.name, Pole.channel, Pole.mode).limit(limit)))


def pole_aggregates(session: Session, q: PoleQuery, limit: int):
    """Per (machine, mode): count, mean/min/max of f and zeta, first and last time."""
    cols = (
        Pole.machine_id, Site.name.label("site"), Machine.name.label("machine"), Machine.type.label("machine_type"),
        Pole.mode, func.count().label("n"),
        func.avg(Pole.f_hz).label("f_mean_hz"), func.min(Pole.f_hz).label("f_min_hz"), func.max(Pole.f_hz).label("f_max_hz"),
        func.avg(Pole.zeta).label("zeta_mean"), func.min(Pole.zeta).label("zeta_min"), func.max(Pole.zeta).label("zeta_max"),
        func.min(Pole.t_ns).label("t_first_ns"), func.max(Pole.t_ns).label("t_last_ns"),
    )
    stmt = _joined(cols, q).group_by(Pole.machine_id, Site.name, Machine.name, Machine.type, Pole.mode)
    return list(session.execute(stmt.order_by(Site.name, Machine.name, Pole.mode).limit(limit)))
