"""Repository: plain functions over a Session. None of them commits; the caller does (the worker
commits after ``save_window`` and ``service.alarms.evaluate`` so a window and its alarms land together).

Times are UTC nanoseconds since the epoch (int) or aware datetimes wherever a time is accepted.
"""
from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime

from sqlalchemy import and_, bindparam, case, func, literal_column, or_, select, text
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from schemas.poles import PoleFrame
from schemas.wire import INFORMATIONAL_FLAGS, WindowHeader
from service.store import models as m
from service.store.partitions import ensure_pole_partitions
from service.store.records import (
    FleetRow,
    MachineOut,
    PolePage,
    PoleRecord,
    TrendRow,
    ZetaBelowRow,
    ns_to_datetime,
    to_ns,
)

MAX_PAGE = 10_000


def _insert(session: Session, table):  # noqa: ANN001, ANN202
    """INSERT with ON CONFLICT support for the session's dialect."""
    name = session.get_bind().dialect.name
    if name == "postgresql":
        return postgresql.insert(table)
    if name == "sqlite":
        return sqlite.insert(table)
    raise ValueError(f"unsupported database dialect {name!r}")


_STATEMENTS: dict[tuple[str, str], object] = {}


def _cached(session: Session, name: str, build):  # noqa: ANN001, ANN202
    """A statement built once per dialect (statements are immutable; building the ON CONFLICT
    ``excluded`` proxies costs more than running them)."""
    key = (name, session.get_bind().dialect.name)
    stmt = _STATEMENTS.get(key)
    if stmt is None:
        # Core tables, not ORM entities: the ORM bulk path adds nothing here but time.
        tables = {"window": m.Window.__table__, "run": m.Run.__table__, "track": m.ModeTrack.__table__,
                  "hourly": m.PoleHourly.__table__}
        stmt = _STATEMENTS[key] = build(_insert(session, tables[name]))
    return stmt


def _get_or_create(session: Session, model, **key) -> int:  # noqa: ANN001
    """Id of the row with ``key`` (its unique columns), inserting it if absent; race-safe."""
    where = [getattr(model, k) == v for k, v in key.items()]
    found = session.execute(select(model.id).where(*where)).scalar_one_or_none()
    if found is not None:
        return found
    session.execute(_insert(session, model).values(**key).on_conflict_do_nothing())
    return session.execute(select(model.id).where(*where)).scalar_one()


_POINT_IDS = (
    select(m.Site.__table__.c.id, m.Machine.__table__.c.id, m.Point.__table__.c.id)
    .join(m.Machine.__table__, m.Machine.__table__.c.site_id == m.Site.__table__.c.id)
    .join(m.Point.__table__, m.Point.__table__.c.machine_id == m.Machine.__table__.c.id)
    .where(m.Site.__table__.c.name == bindparam("site"), m.Machine.__table__.c.name == bindparam("machine"),
           m.Point.__table__.c.name == bindparam("point")))


def ensure_point(session: Session, site: str, machine: str, point: str) -> tuple[int, int, int]:
    """(site_id, machine_id, point_id), created on first sight (one query when they exist)."""
    found = session.execute(_POINT_IDS, {"site": site, "machine": machine, "point": point}).first()
    if found is not None:
        return tuple(found)
    site_id = _get_or_create(session, m.Site, name=site)
    machine_id = _get_or_create(session, m.Machine, site_id=site_id, name=machine)
    point_id = _get_or_create(session, m.Point, machine_id=machine_id, name=point)
    return site_id, machine_id, point_id


def _check_frames(header: WindowHeader, frames: Sequence[PoleFrame]) -> None:
    for fr in frames:
        if (fr.site, fr.machine, fr.point, fr.seq) != (header.site, header.machine, header.point, header.seq):
            raise ValueError(
                f"pole frame {fr.site}/{fr.machine}/{fr.point}#{fr.seq} does not belong to window "
                f"{header.site}/{header.machine}/{header.point}#{header.seq}")
    channels = [fr.channel for fr in frames]
    if len(set(channels)) != len(channels):
        raise ValueError(f"duplicate channels in the pole frames of one window: {channels}")


def _t1(header: WindowHeader) -> int:
    return header.t0_ns + round(header.n / header.fs * 1e9)


def _run_upsert(ins):  # noqa: ANN001, ANN202
    ex = ins.excluded
    return ins.on_conflict_do_update(
        index_elements=["machine_id", "run_key"],
        set_={
            "t_start_ns": case((ex.t_start_ns < m.Run.t_start_ns, ex.t_start_ns), else_=m.Run.t_start_ns),
            "t_end_ns": case((ex.t_end_ns > m.Run.t_end_ns, ex.t_end_ns), else_=m.Run.t_end_ns),
            "rpm_min": case((ex.rpm_min < m.Run.rpm_min, ex.rpm_min), else_=m.Run.rpm_min),
            "rpm_max": case((ex.rpm_max > m.Run.rpm_max, ex.rpm_max), else_=m.Run.rpm_max),
            "state": case((ex.t_end_ns >= m.Run.t_end_ns, ex.state), else_=m.Run.state),
        },
    ).returning(m.Run.id)


def _upsert_run(session: Session, machine_id: int, run_key: str, state: str, t0: int, t1: int,
                rpm_min: float, rpm_max: float) -> int:
    return session.execute(_cached(session, "run", _run_upsert), dict(
        machine_id=machine_id, run_key=run_key, state=state, t_start_ns=t0, t_end_ns=t1, rpm_min=rpm_min,
        rpm_max=rpm_max)).scalar_one()


def save_window(session: Session, header: WindowHeader, frames: Sequence[PoleFrame]) -> bool:
    """Store one window and its pole frames (one per channel); True if new.

    Idempotent by (point, epoch, seq): a duplicate writes nothing and returns False. Site, machine and
    point are created on first sight. Concurrent writers are safe: the window row goes in with
    ON CONFLICT DO NOTHING on the unique (point_id, epoch, seq), so exactly one writer wins (a loser waits
    on the winner's transaction and then sees the conflict).
    """
    return save_windows(session, [(header, frames)])[0]


def save_windows(session: Session, items: Sequence[tuple[WindowHeader, Sequence[PoleFrame]]]) -> list[bool]:
    """Store many windows in a few statements (a backlog, a replay burst); one bool per item, as
    :func:`save_window`. A (point, seq) repeated inside ``items`` is stored once, the first time."""
    for header, frames in items:  # refuse bad frames before anything is created
        _check_frames(header, frames)
    ids: dict[tuple[str, str, str], tuple[int, int, int]] = {}
    for header, _ in items:
        key = (header.site, header.machine, header.point)
        if key not in ids:
            ids[key] = ensure_point(session, *key)
    return store_windows(session, items, [ids[(h.site, h.machine, h.point)] for h, _ in items])


def store_windows(session: Session, items: Sequence[tuple[WindowHeader, Sequence[PoleFrame]]],
                  pids: Sequence[tuple[int, int, int]], writer=None) -> list[bool]:  # noqa: ANN001
    """:func:`save_windows` with the (site_id, machine_id, point_id) of each item already known
    (the worker caches them); one bool per item, True where the window was new. The caller has
    checked the frames (:func:`_check_frames`).

    ``writer`` runs the bulk statements (windows; poles with hourly rollup and mode tracks); the
    default :class:`CoreWriter` uses SQLAlchemy Core executemany on any backend,
    :class:`service.store.pgbulk.PgWriter` one array (``unnest``) statement each on PostgreSQL.
    What is written is decided here, once, for both.
    """
    if not items:
        return []
    writer = writer or CORE_WRITER
    runs: dict[tuple[int, str], list] = {}
    for (header, _), (_, mid, _) in zip(items, pids):
        if header.run_id:
            t0, t1, rpm = header.t0_ns, _t1(header), header.speed_rpm
            r = runs.setdefault((mid, header.run_id), [header.state.value, t0, t1, rpm, rpm, t1])
            if t1 >= r[5]:
                r[0], r[5] = header.state.value, t1
            r[1], r[2], r[3], r[4] = min(r[1], t0), max(r[2], t1), min(r[3], rpm), max(r[4], rpm)
    run_ids = {k: _upsert_run(session, k[0], k[1], r[0], r[1], r[2], r[3], r[4]) for k, r in sorted(runs.items())}

    first: dict[tuple[int, int, int], int] = {}  # (point_id, epoch, seq) -> index of its first item
    values = []
    for i, ((header, _), (_, mid, pid)) in enumerate(zip(items, pids)):
        if (pid, header.epoch, header.seq) in first:
            continue
        first[(pid, header.epoch, header.seq)] = i
        values.append(dict(point_id=pid, epoch=header.epoch, seq=header.seq, t0_ns=header.t0_ns, t1_ns=_t1(header),
                           speed_rpm=header.speed_rpm, state=header.state.value,
                           quality=[q.value for q in header.quality], ok=header.ok,
                           run_id=run_ids.get((mid, header.run_id)) if header.run_id else None))
    values.sort(key=lambda v: (v["point_id"], v["epoch"], v["seq"]))  # one lock order for all writers: no deadlocks
    new = writer.insert_windows(session, values)  # {(point_id, epoch, seq): window id} of the rows let in
    result = [False] * len(items)
    rows: list[dict] = []
    # items order, not RETURNING order: pole ids then follow the windows as one-by-one saves' do
    for key, i in first.items():
        wid = new.get(key)
        if wid is None:
            continue
        result[i] = True
        pid = key[0]
        header, frames = items[i]
        rows += pole_rows(header, frames, wid, pids[i][1], pid)
    insert_pole_rows(session, rows, writer)
    return result


def pole_rows(header: WindowHeader, frames: Sequence[PoleFrame], window_id: int, machine_id: int,
              point_id: int) -> list[dict]:
    """The ``poles`` table rows of one stored window (time and speed denormalised for queries)."""
    rows = []
    for fr in frames:
        fr_ok = header.ok and not any(q not in INFORMATIONAL_FLAGS for q in fr.quality)
        for p in fr.poles:
            rows.append(dict(
                window_id=window_id, machine_id=machine_id, point_id=point_id, t_ns=header.t0_ns,
                speed_rpm=header.speed_rpm, ok=fr_ok, channel=fr.channel, mode=p.mode, f_hz=p.f_hz, zeta=p.zeta,
                re=p.re, im=p.im, f_sd=p.f_sd, zeta_sd=p.zeta_sd, harmonic=p.harmonic, cov_z_rr=p.cov_z[0][0],
                cov_z_ri=p.cov_z[0][1], cov_z_ii=p.cov_z[1][1], cov_fz_ff=p.cov_fz[0][0],
                cov_fz_fz=p.cov_fz[0][1], cov_fz_zz=p.cov_fz[1][1]))
    return rows


def insert_pole_rows(session: Session, rows: list[dict], writer=None) -> None:  # noqa: ANN001
    """Insert new windows' pole rows, with their partitions, mode tracks and hourly rollup. Call it
    only with the poles of new windows (the (point, seq) rule), as both ingest paths do."""
    if rows:
        ensure_pole_partitions(session, {r["t_ns"] for r in rows})
        (writer or CORE_WRITER).insert_poles(session, rows, hourly_values(rows), track_values(rows))


def track_values(rows: list[dict]) -> list[dict]:
    """The ``mode_tracks`` increments of new pole rows, one per (point, channel, mode), in key order
    (sorted: concurrent writers lock in one order, no deadlocks)."""
    agg: dict[tuple[int, str, int], dict] = {}
    for r in rows:
        key = (r["point_id"], r["channel"], r["mode"])
        a = agg.get(key)
        if a is None:
            agg[key] = dict(machine_id=r["machine_id"], point_id=key[0], channel=key[1], mode=key[2],
                            harmonic=r["harmonic"], first_t_ns=r["t_ns"], last_t_ns=r["t_ns"], n=1, f_sum=r["f_hz"],
                            zeta_sum=r["zeta"])
        else:
            a["first_t_ns"], a["last_t_ns"] = min(a["first_t_ns"], r["t_ns"]), max(a["last_t_ns"], r["t_ns"])
            a["n"] += 1
            a["f_sum"] += r["f_hz"]
            a["zeta_sum"] += r["zeta"]
            a["harmonic"] = r["harmonic"]
    return [agg[k] for k in sorted(agg)]


HOUR_NS = 3_600_000_000_000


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


class CoreWriter:
    """The bulk statements of :func:`store_windows` as SQLAlchemy Core executemany (any backend;
    SQLAlchemy's "insertmanyvalues" batches them into few round trips)."""

    def insert_windows(self, session: Session, values: list[dict]) -> dict[tuple[int, int, int], int]:
        # RETURNING yields only the rows ON CONFLICT let in
        stmt = _cached(session, "window", lambda ins: ins.on_conflict_do_nothing(
            index_elements=["point_id", "epoch", "seq"])
                       .returning(ins.table.c.id, ins.table.c.point_id, ins.table.c.epoch, ins.table.c.seq))
        return {(pid, ep, seq): wid for wid, pid, ep, seq in session.execute(stmt, values)}

    def insert_poles(self, session: Session, rows: list[dict], hourly: list[dict], tracks: list[dict]) -> None:
        """The pole rows, and the hourly rollup and mode-track increments derived from them."""
        session.execute(m.Pole.__table__.insert(), rows)
        if hourly:
            session.execute(_cached(session, "hourly", _hourly_upsert), hourly)
        if tracks:
            session.execute(_cached(session, "track", _track_upsert), tracks)


CORE_WRITER = CoreWriter()


def _hourly_upsert(ins):  # noqa: ANN001, ANN202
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


def _track_upsert(ins):  # noqa: ANN001, ANN202
    ex = ins.excluded
    return ins.on_conflict_do_update(
        index_elements=["point_id", "channel", "mode"],
        set_={
            "first_t_ns": case((ex.first_t_ns < m.ModeTrack.first_t_ns, ex.first_t_ns), else_=m.ModeTrack.first_t_ns),
            "last_t_ns": case((ex.last_t_ns > m.ModeTrack.last_t_ns, ex.last_t_ns), else_=m.ModeTrack.last_t_ns),
            "n": m.ModeTrack.n + ex.n,
            "f_sum": m.ModeTrack.f_sum + ex.f_sum,
            "zeta_sum": m.ModeTrack.zeta_sum + ex.zeta_sum,
            "harmonic": ex.harmonic,
        })


# ---------------------------------------------------------------------------------------------
# machines


def _machine_out(session: Session, rows) -> list[MachineOut]:  # noqa: ANN001
    ids = [r.id for r in rows]
    points: dict[int, list[str]] = {i: [] for i in ids}
    last: dict[int, int] = {}
    if ids:
        for mid, name in session.execute(
                select(m.Point.machine_id, m.Point.name).where(m.Point.machine_id.in_(ids)).order_by(m.Point.name)):
            points[mid].append(name)
        last = dict(session.execute(
            select(m.ModeTrack.machine_id, func.max(m.ModeTrack.last_t_ns))
            .where(m.ModeTrack.machine_id.in_(ids)).group_by(m.ModeTrack.machine_id)).all())
    return [MachineOut(id=r.id, site=r.site, name=r.name, type=r.type, points=points[r.id], last_t_ns=last.get(r.id))
            for r in rows]


def _machine_select():  # noqa: ANN202
    return select(m.Machine.id, m.Machine.name, m.Machine.type, m.Site.name.label("site")).join(m.Site)


def list_machines(session: Session, *, site: str | None = None) -> list[MachineOut]:
    """All machines (optionally of one site), ordered by site and name."""
    q = _machine_select().order_by(m.Site.name, m.Machine.name)
    if site is not None:
        q = q.where(m.Site.name == site)
    return _machine_out(session, session.execute(q).all())


def get_machine(session: Session, machine_id: int) -> MachineOut | None:
    rows = session.execute(_machine_select().where(m.Machine.id == machine_id)).all()
    return _machine_out(session, rows)[0] if rows else None


def find_machine(session: Session, site: str, machine: str) -> int | None:
    """Machine id by (site, machine) names, or None."""
    return session.execute(
        select(m.Machine.id).join(m.Site).where(m.Site.name == site, m.Machine.name == machine)).scalar_one_or_none()


def set_machine_type(session: Session, machine_id: int, type_: str | None) -> None:
    machine = session.get(m.Machine, machine_id)
    if machine is None:
        raise LookupError(f"no machine with id {machine_id}")
    machine.type = type_


# ---------------------------------------------------------------------------------------------
# pole queries


def encode_cursor(t_ns: int, pole_id: int) -> str:
    return f"{t_ns}.{pole_id}"


def decode_cursor(cursor: str) -> tuple[int, int]:
    try:
        t_s, id_s = cursor.split(".")
        return int(t_s), int(id_s)
    except (AttributeError, ValueError):
        raise ValueError(f"bad cursor {cursor!r}: pass back a next_cursor returned by a previous page") from None


def _check_limit(limit: int) -> int:
    if not isinstance(limit, int) or not 1 <= limit <= MAX_PAGE:
        raise ValueError(f"limit must be an integer in 1..{MAX_PAGE}, got {limit!r}")
    return limit


_POLE_FIELDS = frozenset(PoleRecord.model_fields)


def _pole_record(v: dict, point_names: dict[int, str], times: dict[int, datetime]) -> PoleRecord:
    """A PoleRecord from one pole row (as a dict) without validation (the values come from our own
    typed columns). Pages are up to 10^4 of these and ``model_construct`` costs ~25 us each, 6x
    what setting the four attributes it sets costs; tests/store check the result equals a
    validated one."""
    t_ns = v["t_ns"]
    t = times.get(t_ns)
    if t is None:
        t = times[t_ns] = ns_to_datetime(t_ns)
    ri, fz = v["cov_z_ri"], v["cov_fz_fz"]
    rec = object.__new__(PoleRecord)
    object.__setattr__(rec, "__dict__", {  # in field order: the serializer follows it
        "id": v["id"], "machine_id": v["machine_id"], "point_id": v["point_id"],
        "point": point_names.get(v["point_id"], ""), "window_id": v["window_id"], "t_ns": t_ns, "t": t,
        "speed_rpm": v["speed_rpm"], "ok": v["ok"], "channel": v["channel"], "mode": v["mode"], "f_hz": v["f_hz"],
        "zeta": v["zeta"], "re": v["re"], "im": v["im"], "f_sd": v["f_sd"], "zeta_sd": v["zeta_sd"],
        "harmonic": v["harmonic"], "cov_z": [[v["cov_z_rr"], ri], [ri, v["cov_z_ii"]]],
        "cov_fz": [[v["cov_fz_ff"], fz], [fz, v["cov_fz_zz"]]]})
    object.__setattr__(rec, "__pydantic_fields_set__", _POLE_FIELDS)
    object.__setattr__(rec, "__pydantic_extra__", None)
    object.__setattr__(rec, "__pydantic_private__", None)
    return rec


def _page(session: Session, q, limit: int, cursor: str | None) -> PolePage:  # noqa: ANN001
    """One keyset page of ``q`` ordered by (t_ns, id), read in order from the (machine, t, id) or
    (t, id) index and stopped after the page."""
    limit = _check_limit(limit)
    if cursor is not None:
        ct, cid = decode_cursor(cursor)
        # the plain t_ns bound lets both backends start the index scan at the cursor
        q = q.where(m.Pole.t_ns >= ct, or_(m.Pole.t_ns > ct, and_(m.Pole.t_ns == ct, m.Pole.id > cid)))
    rows = session.execute(q.order_by(m.Pole.t_ns, m.Pole.id).limit(limit + 1)).all()
    more = len(rows) > limit
    rows = rows[:limit]
    pids = {r.point_id for r in rows}
    names = dict(session.execute(select(m.Point.id, m.Point.name).where(m.Point.id.in_(pids))).all()) if pids else {}
    times: dict[int, datetime] = {}
    fields = rows[0]._fields if rows else ()
    items = [_pole_record(dict(zip(fields, r)), names, times) for r in rows]
    return PolePage(items=items, next_cursor=encode_cursor(rows[-1].t_ns, rows[-1].id) if more else None)


def _pole_filters(q, *, t_from, t_to, rpm_min, rpm_max, mode, channel, ok_only):  # noqa: ANN001, ANN202
    t_from, t_to = to_ns(t_from), to_ns(t_to)
    if t_from is not None:
        q = q.where(m.Pole.t_ns >= t_from)
    if t_to is not None:
        q = q.where(m.Pole.t_ns < t_to)
    if rpm_min is not None:
        q = q.where(m.Pole.speed_rpm >= rpm_min)
    if rpm_max is not None:
        q = q.where(m.Pole.speed_rpm <= rpm_max)
    if mode is not None:
        q = q.where(m.Pole.mode == mode)
    if channel is not None:
        q = q.where(m.Pole.channel == channel)
    if ok_only:
        q = q.where(m.Pole.ok.is_(True))
    return q


def pole_history(
    session: Session, machine_id: int, *, t_from: datetime | int | None = None, t_to: datetime | int | None = None,
    rpm_min: float | None = None, rpm_max: float | None = None, mode: int | None = None,
    point_id: int | None = None, channel: str | None = None, ok_only: bool = False,
    limit: int = 1000, cursor: str | None = None,
) -> PolePage:
    """Poles of one machine, oldest first, keyset-paginated over (t_ns, id); ``t_to`` exclusive."""
    q = select(*m.Pole.__table__.c).where(m.Pole.machine_id == machine_id)
    if point_id is not None:
        q = q.where(m.Pole.point_id == point_id)
    q = _pole_filters(q, t_from=t_from, t_to=t_to, rpm_min=rpm_min, rpm_max=rpm_max, mode=mode,
                      channel=channel, ok_only=ok_only)
    # one ordered scan of the (machine, t, id) index (migration 0006); no per-point merge needed
    return _page(session, q, limit, cursor)


def fleet_poles(
    session: Session, *, t_from: datetime | int, t_to: datetime | int | None = None, mode: int | None = None,
    site: str | None = None, ok_only: bool = False, limit: int = 1000, cursor: str | None = None,
) -> PolePage:
    """Poles of every machine in [t_from, t_to), oldest first, keyset-paginated."""
    if t_from is None:
        raise ValueError("fleet_poles needs t_from: a fleet-wide query must be bounded in time")
    q = select(*m.Pole.__table__.c)
    if site is not None:
        ids = select(m.Machine.id).join(m.Site).where(m.Site.name == site)
        q = q.where(m.Pole.machine_id.in_(ids))
    q = _pole_filters(q, t_from=t_from, t_to=t_to, rpm_min=None, rpm_max=None, mode=mode, channel=None,
                      ok_only=ok_only)
    return _page(session, q, limit, cursor)


def machines_zeta_below(
    session: Session, *, zeta_max: float = 0.02, mode: int = 1, t_from: datetime | int,
    t_to: datetime | int | None = None, ok_only: bool = True,
) -> list[ZetaBelowRow]:
    """Machines with a pole of ``mode`` whose damping ratio fell below ``zeta_max`` in [t_from, t_to):
    lowest zeta, how many poles were below, first and last time below [UTC ns].

    The hourly rollup's ``zeta_min`` names the (machine, point, hour)s that can hold such a pole;
    only those hours of the poles are read (through the (machine, point, t) index)."""
    t_from, t_to = to_ns(t_from), to_ns(t_to)
    if t_from is None:
        raise ValueError("machines_zeta_below needs t_from: a fleet-wide query must be bounded in time")
    H, P = m.PoleHourly, m.Pole
    q = (select(H.machine_id, H.point_id, H.hour).distinct()
         .where(H.mode == mode, H.zeta_min < zeta_max, H.hour >= t_from // HOUR_NS))
    if t_to is not None:
        q = q.where(H.hour <= (t_to - 1) // HOUR_NS)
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
    ranges = [and_(P.machine_id == mid, P.point_id == pid, P.t_ns >= max(h0 * HOUR_NS, t_from),
                   P.t_ns < (h1 * HOUR_NS if t_to is None else min(h1 * HOUR_NS, t_to)))
              for (mid, pid), sp in spans.items() for h0, h1 in sp]
    q = (select(P.machine_id, func.min(P.zeta).label("min_zeta"), func.count().label("n"),
                func.min(P.t_ns).label("first"), func.max(P.t_ns).label("last"))
         .where(or_(*ranges), P.mode == mode, P.zeta < zeta_max)
         .group_by(P.machine_id))
    if ok_only:
        q = q.where(P.ok.is_(True))
    rows = session.execute(q).all()
    if not rows:
        return []
    names = {r.id: (r.site, r.name) for r in session.execute(
        _machine_select().where(m.Machine.id.in_([r.machine_id for r in rows]))).all()}
    out = [ZetaBelowRow(machine_id=r.machine_id, site=names[r.machine_id][0], machine=names[r.machine_id][1],
                        mode=mode, min_zeta=r.min_zeta, n=r.n, first_t_ns=r.first, last_t_ns=r.last) for r in rows]
    return sorted(out, key=lambda r: r.min_zeta)


def _merge(acc: dict, key, n, f_sum, f_min, f_max, z_sum, z_min, t_max) -> None:  # noqa: ANN001
    a = acc.get(key)
    if a is None:
        acc[key] = [n, f_sum, f_min, f_max, z_sum, z_min, t_max]
    else:
        a[0] += n
        a[1] += f_sum
        a[2], a[3] = min(a[2], f_min), max(a[3], f_max)
        a[4] += z_sum
        a[5] = min(a[5], z_min)
        a[6] = max(a[6], t_max)


def _hour_span(t_from: int, t_to: int | None) -> tuple[int, int | None]:
    """Whole UTC hours inside [t_from, t_to): [first hour, end hour) (end None: unbounded)."""
    h0 = -(-t_from // HOUR_NS)
    h1 = None if t_to is None else t_to // HOUR_NS
    return h0, h1


def pole_trend(
    session: Session, machine_id: int, *, t_from: datetime | int, t_to: datetime | int, bucket_s: float = 3600.0,
    mode: int | None = None, ok_only: bool = True,
) -> list[TrendRow]:
    """Poles of one machine in [t_from, t_to) aggregated into buckets of ``bucket_s`` seconds
    (bucket k starts at t_from + k bucket_s): count, mean/min/max f [Hz], mean/min zeta.

    When every bucket is made of whole UTC hours (t_from on an hour, bucket_s a multiple of
    3600 s) the whole hours come from the ``pole_hourly`` rollup and only a partial last hour from
    the poles; otherwise every pole in range is aggregated. Both give the same numbers (the
    rollup holds exact sums, minima and maxima)."""
    t_from, t_to = to_ns(t_from), to_ns(t_to)
    if t_from is None or t_to is None or t_to <= t_from:
        raise ValueError(f"pole_trend needs t_from < t_to, got {t_from}, {t_to}")
    width = int(round(bucket_s * 1e9))
    if width <= 0 or (t_to - t_from) // width > 100_000:
        raise ValueError(f"bucket_s={bucket_s} gives too many buckets (at most 100000)")
    acc: dict[tuple, list] = {}
    raw_from = t_from
    if t_from % HOUR_NS == 0 and width % HOUR_NS == 0:
        h0, h1 = _hour_span(t_from, t_to)
        if h1 > h0:
            H = m.PoleHourly
            q = (select(H.point_id, H.channel, H.mode, H.hour, H.n, H.f_sum, H.f_min, H.f_max, H.zeta_sum,
                        H.zeta_min, H.t_max_ns).where(H.machine_id == machine_id, H.hour >= h0, H.hour < h1))
            if mode is not None:
                q = q.where(H.mode == mode)
            if ok_only:
                q = q.where(H.ok.is_(True))
            for r in session.execute(q):
                _merge(acc, (r[0], r[1], r[2], (r[3] * HOUR_NS - t_from) // width), *r[4:])
            raw_from = h1 * HOUR_NS
    if raw_from < t_to:
        for r in _raw_trend(session, machine_id, raw_from, t_to, t_from, width, mode, ok_only):
            _merge(acc, (r[0], r[1], r[2], int(r[3])), *r[4:])
    return [TrendRow(point_id=k[0], channel=k[1], mode=k[2], t_ns=t_from + k[3] * width, n=a[0], f_hz_mean=a[1] / a[0],
                     f_hz_min=a[2], f_hz_max=a[3], zeta_mean=a[4] / a[0], zeta_min=a[5])
            for k, a in sorted(acc.items())]


def _raw_trend(session: Session, machine_id: int, lo: int, hi: int, t_from: int, width: int, mode: int | None,
               ok_only: bool) -> list:
    """(point, channel, mode, bucket, n, sum f, min f, max f, sum zeta, min zeta, max t) of the
    poles in [lo, hi), bucket k = (t - t_from) // width."""
    P = m.Pole
    # Integer division of BIGINTs on both backends; the integers are inlined so SELECT and GROUP BY
    # carry the same expression (PostgreSQL cannot match two separate bound parameters).
    bucket = (P.t_ns - literal_column(str(int(t_from)))).self_group().op("/")(literal_column(str(width)))
    pg = session.get_bind().dialect.name == "postgresql"
    if pg:
        # The planner cannot count the buckets of an expression and sorts ~10^5 rows (a machine's
        # week) to group them; there are only hundreds of groups, so hash them (measured 217 -> 127 ms).
        session.execute(text("SET LOCAL enable_sort = off"))
    q = (select(P.point_id, P.channel, P.mode, bucket.label("b"), func.count().label("n"),
                func.sum(P.f_hz), func.min(P.f_hz), func.max(P.f_hz), func.sum(P.zeta), func.min(P.zeta),
                func.max(P.t_ns))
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


def _summary_filters(q, table, key, lo, hi, mode, ok_only):
    """The fleet summary's filters, alike for the hourly rollup (key = hour) and raw poles (t_ns)."""
    q = q.where(key >= lo)
    if hi is not None:
        q = q.where(key < hi)
    if mode is not None:
        q = q.where(table.mode == mode)
    if ok_only:
        q = q.where(table.ok.is_(True))
    return q


def fleet_summary(
    session: Session, *, t_from: datetime | int, t_to: datetime | int | None = None, mode: int | None = None,
    ok_only: bool = True,
) -> list[FleetRow]:
    """Every machine with poles in [t_from, t_to): per mode count, mean f, mean and min zeta, last
    pole time. Whole UTC hours come from the ``pole_hourly`` rollup, the partial hours at either
    end from the poles."""
    t_from, t_to = to_ns(t_from), to_ns(t_to)
    if t_from is None:
        raise ValueError("fleet_summary needs t_from: a fleet-wide query must be bounded in time")
    if t_to is not None and t_to <= t_from:
        return []
    h0, h1 = _hour_span(t_from, t_to)
    acc: dict[tuple, list] = {}
    if h1 is None or h1 > h0:
        H = m.PoleHourly
        q = (select(H.machine_id, H.mode, func.sum(H.n), func.sum(H.f_sum), func.min(H.f_min), func.max(H.f_max),
                    func.sum(H.zeta_sum), func.min(H.zeta_min), func.max(H.t_max_ns))
             .group_by(H.machine_id, H.mode))
        for r in session.execute(_summary_filters(q, H, H.hour, h0, h1, mode, ok_only)):
            _merge(acc, (r[0], r[1]), int(r[2]), *r[3:])
        raw = [(t_from, h0 * HOUR_NS)] + ([] if h1 is None else [(h1 * HOUR_NS, t_to)])
    else:
        raw = [(t_from, t_to)]
    P = m.Pole
    for lo, hi in raw:
        if hi is not None and hi <= lo:
            continue
        q = (select(P.machine_id, P.mode, func.count(), func.sum(P.f_hz), func.min(P.f_hz), func.max(P.f_hz),
                    func.sum(P.zeta), func.min(P.zeta), func.max(P.t_ns))
             .group_by(P.machine_id, P.mode))
        for r in session.execute(_summary_filters(q, P, P.t_ns, lo, hi, mode, ok_only)):
            _merge(acc, (r[0], r[1]), *r[2:])
    if not acc:
        return []
    names = {r.id: (r.site, r.name) for r in session.execute(
        _machine_select().where(m.Machine.id.in_({k[0] for k in acc}))).all()}
    out = [FleetRow(machine_id=k[0], site=names[k[0]][0], machine=names[k[0]][1], mode=k[1], n=a[0],
                    f_hz_mean=a[1] / a[0], zeta_mean=a[4] / a[0], zeta_min=a[5], last_t_ns=a[6])
           for k, a in acc.items()]
    return sorted(out, key=lambda x: (x.site, x.machine, x.mode))


def count_windows(
    session: Session, *, machine_id: int | None = None, point_id: int | None = None,
    t_from: datetime | int | None = None, t_to: datetime | int | None = None, ok: bool | None = None,
) -> int:
    """Number of stored windows matching the filters (``t_to`` exclusive, on window start)."""
    q = select(func.count()).select_from(m.Window)
    if machine_id is not None:
        q = q.join(m.Point, m.Point.id == m.Window.point_id).where(m.Point.machine_id == machine_id)
    if point_id is not None:
        q = q.where(m.Window.point_id == point_id)
    t_from, t_to = to_ns(t_from), to_ns(t_to)
    if t_from is not None:
        q = q.where(m.Window.t0_ns >= t_from)
    if t_to is not None:
        q = q.where(m.Window.t0_ns < t_to)
    if ok is not None:
        q = q.where(m.Window.ok.is_(ok))
    return session.execute(q).scalar_one()


def stored_seqs(session: Session, point_id: int, seqs: Sequence[int]) -> list[int]:
    """Which of ``seqs`` are stored for ``point_id`` (for acknowledging to the edge)."""
    if not seqs:
        return []
    return sorted(session.execute(
        select(m.Window.seq).where(m.Window.point_id == point_id, m.Window.seq.in_(list(seqs)))).scalars())


def list_points(session: Session, machine_id: int) -> dict[int, str]:
    """{point_id: name} of one machine."""
    return dict(session.execute(select(m.Point.id, m.Point.name).where(m.Point.machine_id == machine_id)).all())


def mode_tracks(session: Session, machine_id: int) -> list[dict]:
    """Tracked modes of one machine with first/last sight and mean f [Hz] and zeta [-]."""
    rows = session.execute(
        select(m.ModeTrack, m.Point.name).join(m.Point, m.Point.id == m.ModeTrack.point_id)
        .where(m.ModeTrack.machine_id == machine_id).order_by(m.Point.name, m.ModeTrack.channel, m.ModeTrack.mode)).all()
    return [dict(point=name, channel=t.channel, mode=t.mode, label=t.label, harmonic=t.harmonic,
                 first_t_ns=t.first_t_ns, last_t_ns=t.last_t_ns, n=t.n, f_hz_mean=t.f_sum / t.n,
                 zeta_mean=t.zeta_sum / t.n) for t, name in rows]


def save_report(session: Session, machine_id: int, *, kind: str, summary: str, body: dict,
                cause: str | None = None, run_id: int | None = None) -> int:
    """Store a diagnosis report; returns its id."""
    row = m.DiagnosisReport(machine_id=machine_id, kind=kind, summary=summary, body=body, cause=cause, run_id=run_id)
    session.add(row)
    session.flush()
    return row.id


def list_reports(session: Session, machine_id: int, *, limit: int = 100) -> list[m.DiagnosisReport]:
    return list(session.execute(
        select(m.DiagnosisReport).where(m.DiagnosisReport.machine_id == machine_id)
        .order_by(m.DiagnosisReport.created_at.desc(), m.DiagnosisReport.id.desc()).limit(_check_limit(limit))).scalars())
