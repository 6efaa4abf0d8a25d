"""Dashboard data for the run page and the orbit chooser: what the public API does not carry.

* ``GET /api/v1/dashboard/runs/{id}``: one run with its machine (id, site, name), its time range in
  ns and ISO UTC (the page asks the pole history for exactly that range) and its stored windows
  (id, time, speed, point), so the page can offer a window for the 1X orbit
  (``GET /api/v1/windows/{id}/orbit``).
* ``GET /api/v1/dashboard/machines/{id}/windows``: the newest stored windows of a machine (the
  orbit chooser of the machine page).

The diagnosis, the Bode series and the orbit themselves come from the public API
(``/runs/{id}/diagnosis``, ``/runs/{id}/bode``, ``/windows/{id}/orbit``); speeds are rpm here
because they are shown as such.
"""
from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query
from sqlalchemy import select

from service.api.auth import Viewer
from service.api.deps import IdPath, SessionDep
from service.store import models as m
from service.store.machines import get_machine

router = APIRouter(prefix="/dashboard", tags=["dashboard"])
MAX_WINDOWS = 5000


def iso_ns(t_ns: int) -> str:
    """ISO 8601 UTC of an epoch time in ns, to the microsecond (what the API's query times take)."""
    return datetime.fromtimestamp(t_ns // 1000 / 1e6, UTC).isoformat().replace("+00:00", "Z")


def _window_rows(session, where, limit: int, newest_first: bool) -> list[dict]:
    order = m.Window.t0_ns.desc() if newest_first else m.Window.t0_ns
    rows = session.execute(
        select(m.Window.id, m.Window.t0_ns, m.Window.speed_rpm, m.Window.state, m.Window.ok, m.Window.run_id, m.Point.name)
        .join(m.Point, m.Point.id == m.Window.point_id).where(*where).order_by(order, m.Window.id).limit(limit)).all()
    return [{"id": r[0], "t_ns": r[1], "t": iso_ns(r[1]), "speed_rpm": r[2], "state": r[3], "ok": r[4],
             "run_id": r[5], "point": r[6]} for r in rows]


@router.get("/runs/{run_id}", summary="One run with its machine, time range and stored windows")
def run_context(run_id: IdPath, session: SessionDep, _: Viewer) -> dict:
    run = session.get(m.Run, run_id)
    if run is None:
        raise HTTPException(404, f"run {run_id} not found")
    machine = get_machine(session, run.machine_id)
    windows = _window_rows(session, [m.Window.run_id == run_id], MAX_WINDOWS, newest_first=False)
    return {
        "id": run.id, "run_key": run.run_key, "state": run.state, "closed": run.closed,
        "machine_id": run.machine_id, "site": machine.site if machine else None, "machine": machine.name if machine else None,
        "t_start_ns": run.t_start_ns, "t_end_ns": run.t_end_ns, "t_start": iso_ns(run.t_start_ns),
        # exclusive end for the pole history: one microsecond past the run's last window START (poles
        # carry their window's start; the run's end is the last window's end, where the next run may begin)
        "t_end": iso_ns(run.t_end_ns),
        "t_end_query": iso_ns((max(w["t_ns"] for w in windows) if windows else run.t_end_ns) + 1000),
        "rpm_min": run.rpm_min, "rpm_max": run.rpm_max,
        "windows": windows,
    }


@router.get("/machines/{machine_id}/windows", summary="Newest stored windows of a machine")
def machine_windows(
    machine_id: IdPath, session: SessionDep, _: Viewer,
    limit: Annotated[int, Query(ge=1, le=MAX_WINDOWS, description="newest windows returned at most")] = 50,
) -> dict:
    if get_machine(session, machine_id) is None:
        raise HTTPException(404, f"machine {machine_id} not found")
    point_ids = select(m.Point.id).where(m.Point.machine_id == machine_id)
    return {"machine_id": machine_id,
            "windows": _window_rows(session, [m.Window.point_id.in_(point_ids)], limit, newest_first=True)}
