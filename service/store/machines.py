"""Machines, their points and mode tracks, and diagnosis reports."""
from __future__ import annotations

from collections.abc import Iterable

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from schemas.api import MachineOut
from service.store import models as m
from service.store.paging import check_limit


def _machine_select():
    return select(m.Machine.id, m.Machine.name, m.Machine.type, m.Site.name.label("site")).join(m.Site)


def _machine_out(session: Session, rows) -> list[MachineOut]:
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


def list_machines(session: Session, *, site: str | None = None, type_: str | None = None) -> list[MachineOut]:
    """All machines (optionally of one site and/or type), ordered by site and name."""
    q = _machine_select().order_by(m.Site.name, m.Machine.name)
    if site is not None:
        q = q.where(m.Site.name == site)
    if type_ is not None:
        q = q.where(m.Machine.type == type_)
    return _machine_out(session, session.execute(q).all())


def get_machine(session: Session, machine_id: int) -> MachineOut | None:
    rows = session.execute(_machine_select().where(m.Machine.id == machine_id)).all()
    return _machine_out(session, rows)[0] if rows else None


def find_machine(session: Session, site: str, machine: str) -> int | None:
    """Machine id by (site, machine) names, or None."""
    return session.execute(
        select(m.Machine.id).join(m.Site).where(m.Site.name == site, m.Machine.name == machine)).scalar_one_or_none()


def machine_names(session: Session, ids: Iterable[int]) -> dict[int, tuple[str, str, str | None]]:
    """{machine_id: (site, machine, type)} of ``ids`` (unknown ids left out)."""
    ids = set(ids)
    if not ids:
        return {}
    return {r.id: (r.site, r.name, r.type) for r in session.execute(_machine_select().where(m.Machine.id.in_(ids)))}


def set_machine_type(session: Session, machine_id: int, type_: str | None) -> None:
    machine = session.get(m.Machine, machine_id)
    if machine is None:
        raise LookupError(f"no machine with id {machine_id}")
    machine.type = type_


def list_points(session: Session, machine_id: int) -> dict[int, str]:
    """{point_id: name} of one machine."""
    return dict(session.execute(select(m.Point.id, m.Point.name).where(m.Point.machine_id == machine_id)).all())


def list_runs(session: Session, machine_id: int) -> list[m.Run]:
    """Transients (startups, coastdowns) of one machine, oldest first."""
    return list(session.execute(select(m.Run).where(m.Run.machine_id == machine_id).order_by(m.Run.t_start_ns)).scalars())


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
        .order_by(m.DiagnosisReport.created_at.desc(), m.DiagnosisReport.id.desc()).limit(check_limit(limit))).scalars())
