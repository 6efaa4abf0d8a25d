"""The store's machines and points, for :class:`service.ingest.admission.Registry`, and
registering a machine by hand (``polewatch register``) for workers run with ``--register known``."""
from __future__ import annotations

from collections.abc import Callable

from sqlalchemy import select
from sqlalchemy.orm import Session

from schemas import keys
from service.store import models as m
from service.store.repository import ensure_point, find_machine

__all__ = ["known_loader", "register_machine"]


def known_loader(session_factory) -> Callable[[], tuple[set, set]]:
    """A ``load_known`` reading ({(site, machine, point)}, {(site, machine)}) from the store."""

    def load() -> tuple[set, set]:
        with session_factory() as s:
            machines = {(site, name) for site, name in s.execute(
                select(m.Site.name, m.Machine.name).join(m.Machine, m.Machine.site_id == m.Site.id))}
            points = {tuple(r) for r in s.execute(
                select(m.Site.name, m.Machine.name, m.Point.name)
                .join(m.Machine, m.Machine.site_id == m.Site.id).join(m.Point, m.Point.machine_id == m.Machine.id))}
        return points, machines

    return load


def register_machine(session: Session, site: str, machine: str, points: list[str] = ()) -> int:
    """Create site and machine (and ``points``) if absent, names checked; the machine id. The
    caller commits."""
    for kind, value in (("site", site), ("machine", machine), *(("point", p) for p in points)):
        keys.check_name(kind, value)
    mid = find_machine(session, site, machine)
    if mid is None:
        site_id = session.execute(select(m.Site.id).where(m.Site.name == site)).scalar_one_or_none()
        if site_id is None:
            row = m.Site(name=site)
            session.add(row)
            session.flush()
            site_id = row.id
        row = m.Machine(site_id=site_id, name=machine)
        session.add(row)
        session.flush()
        mid = row.id
    for p in points:
        ensure_point(session, site, machine, p)
    return mid
