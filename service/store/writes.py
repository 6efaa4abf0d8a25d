"""Writers: windows, their poles, and what is derived from them (runs, mode tracks, the hourly
rollup) in the caller's transaction. None of them commits; the caller does (the worker commits
after ``save_windows`` and ``service.alarms.evaluate`` so a window and its alarms land together).

Idempotent by (point, epoch, seq): the window row goes in with ``INSERT ... ON CONFLICT (point_id, epoch, seq)
DO NOTHING RETURNING``; only the winner writes poles. Rows go in sorted by their unique keys, one
lock order for every writer (no deadlocks).
"""
from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import bindparam, case, select
from sqlalchemy.orm import Session

from schemas.poles import PoleFrame
from schemas.wire import WindowHeader, quality_ok
from service.store import models as m
from service.store.partitions import ensure_pole_partitions
from service.store.rollup import hourly_upsert, hourly_values
from service.store.sql import cached_insert, dialect_insert

Item = tuple[WindowHeader, Sequence[PoleFrame]]


def _get_or_create(session: Session, model, **key) -> int:
    """Id of the row with ``key`` (its unique columns), inserting it if absent; race-safe."""
    where = [getattr(model, k) == v for k, v in key.items()]
    found = session.execute(select(model.id).where(*where)).scalar_one_or_none()
    if found is not None:
        return found
    session.execute(dialect_insert(session, model).values(**key).on_conflict_do_nothing())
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


def check_frames(header: WindowHeader, frames: Sequence[PoleFrame]) -> None:
    """ValueError unless every frame belongs to ``header``'s window and no channel repeats."""
    for fr in frames:
        if (fr.site, fr.machine, fr.point, fr.seq) != (header.site, header.machine, header.point, header.seq):
            raise ValueError(
                f"pole frame {fr.site}/{fr.machine}/{fr.point}#{fr.seq} does not belong to window "
                f"{header.site}/{header.machine}/{header.point}#{header.seq}")
    channels = [fr.channel for fr in frames]
    if len(set(channels)) != len(channels):
        raise ValueError(f"duplicate channels in the pole frames of one window: {channels}")


def _t1(header: WindowHeader) -> int:
    return header.t1_ns


def _run_upsert(ins):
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


def _track_upsert(ins):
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


def _upsert_run(session: Session, machine_id: int, run_key: str, state: str, t0: int, t1: int,
                rpm_min: float, rpm_max: float) -> int:
    stmt = cached_insert(session, "run", m.Run.__table__, _run_upsert)
    return session.execute(stmt, dict(machine_id=machine_id, run_key=run_key, state=state, t_start_ns=t0,
                                      t_end_ns=t1, rpm_min=rpm_min, rpm_max=rpm_max)).scalar_one()


def save_window(session: Session, header: WindowHeader, frames: Sequence[PoleFrame]) -> bool:
    """Store one window and its pole frames (one per channel); True if new.

    Idempotent by (point, epoch, seq): a duplicate writes nothing and returns False. Site, machine and
    point are created on first sight. Concurrent writers are safe: exactly one writer wins (a loser
    waits on the winner's transaction and then sees the conflict).
    """
    return save_windows(session, [(header, frames)])[0]


def save_windows(session: Session, items: Sequence[Item]) -> list[bool]:
    """Store many windows in a few statements (a backlog, a replay burst); one bool per item, as
    :func:`save_window`. A (point, epoch, seq) repeated inside ``items`` is stored once, the first time."""
    for header, frames in items:  # refuse bad frames before anything is created
        check_frames(header, frames)
    ids: dict[tuple[str, str, str], tuple[int, int, int]] = {}
    for header, _ in items:
        key = (header.site, header.machine, header.point)
        if key not in ids:
            ids[key] = ensure_point(session, *key)
    return store_windows(session, items, [ids[(h.site, h.machine, h.point)] for h, _ in items])


def store_windows(session: Session, items: Sequence[Item], pids: Sequence[tuple[int, int, int]],
                  writer=None) -> list[bool]:
    """:func:`save_windows` with the (site_id, machine_id, point_id) of each item already known
    (the worker caches them); one bool per item, True where the window was new. The caller has
    checked the frames (:func:`check_frames`).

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
        fr_ok = header.ok and quality_ok(fr.quality)
        for p in fr.poles:
            rows.append(dict(
                window_id=window_id, machine_id=machine_id, point_id=point_id, t_ns=header.t0_ns,
                speed_rpm=header.speed_rpm, ok=fr_ok, channel=fr.channel, mode=p.mode, f_hz=p.f_hz, zeta=p.zeta,
                re=p.re, im=p.im, f_sd=p.f_sd, zeta_sd=p.zeta_sd, harmonic=p.harmonic, cov_z_rr=p.cov_z[0][0],
                cov_z_ri=p.cov_z[0][1], cov_z_ii=p.cov_z[1][1], cov_fz_ff=p.cov_fz[0][0],
                cov_fz_fz=p.cov_fz[0][1], cov_fz_zz=p.cov_fz[1][1]))
    return rows


def insert_pole_rows(session: Session, rows: list[dict], writer=None) -> None:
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


class CoreWriter:
    """The bulk statements of :func:`store_windows` as SQLAlchemy Core executemany (any backend;
    SQLAlchemy's "insertmanyvalues" batches them into few round trips)."""

    def insert_windows(self, session: Session, values: list[dict]) -> dict[tuple[int, int, int], int]:
        # RETURNING yields only the rows ON CONFLICT let in
        stmt = cached_insert(session, "window", m.Window.__table__,
                             lambda ins: ins.on_conflict_do_nothing(index_elements=["point_id", "epoch", "seq"])
                             .returning(ins.table.c.id, ins.table.c.point_id, ins.table.c.epoch, ins.table.c.seq))
        return {(pid, ep, seq): wid for wid, pid, ep, seq in session.execute(stmt, values)}

    def insert_poles(self, session: Session, rows: list[dict], hourly: list[dict], tracks: list[dict]) -> None:
        """The pole rows, and the hourly rollup and mode-track increments derived from them."""
        session.execute(m.Pole.__table__.insert(), rows)
        if hourly:
            session.execute(cached_insert(session, "hourly", m.PoleHourly.__table__, hourly_upsert), hourly)
        if tracks:
            session.execute(cached_insert(session, "track", m.ModeTrack.__table__, _track_upsert), tracks)


CORE_WRITER = CoreWriter()
