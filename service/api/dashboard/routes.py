"""Dashboard data routes: what the pictures need and the public API does not carry.

* ``GET /api/v1/dashboard/me``: name and role of the caller's token, so the page shows the
  acknowledge/shelve buttons only to operators and above (the API enforces it regardless).
* ``GET /api/v1/dashboard/machines/{id}/polemap``: poles with their full 2x2 covariances
  (``cov_z``, ``cov_fz``: ellipses are drawn from them, never at a fixed size), each tagged with its
  window's transient state and run, plus the reference classes that apply to the machine.
* ``GET /api/v1/dashboard/machines/{id}/live``: recent window spectra (waterfall) and the latest
  orbit per point, from window frames seen on the Zenoh bus (:mod:`.live`); empty without Zenoh.
* run context and window lists for the run page and the 1X orbit chooser: :mod:`.windows`.
"""
from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, FastAPI, HTTPException, Query, Request
from fastapi.staticfiles import StaticFiles
from sqlalchemy import or_, select
from starlette.routing import Mount

from service.api.auth import Viewer
from service.api.deps import SessionDep
from service.store import models as m
from service.store.latest import window_states
from service.store.machines import get_machine, list_runs
from service.store.queries import newest_poles
from service.store.records import PoleRecord

STATIC_DIR = Path(__file__).resolve().parent / "static"
MAX_POLES = 20_000
PAGE = 5000
_POLE_FIELDS = [f.name for f in fields(PoleRecord)]

router = APIRouter(prefix="/dashboard", tags=["dashboard"])


@router.get("/me", summary="Name and role of the calling token")
def me(principal: Viewer) -> dict:
    return {"name": principal.name, "role": principal.role, "can_ack": principal.can("operator"),
            "can_engineer": principal.can("engineer")}


@router.get("/machines/{machine_id}/polemap", summary="Poles with covariances, runs and reference classes")
def polemap(
    machine_id: int,
    session: SessionDep,
    _: Viewer,
    limit: Annotated[int, Query(ge=1, le=MAX_POLES, description="newest poles returned at most")] = 5000,
    include_harmonics: bool = False,
) -> dict:
    if get_machine(session, machine_id) is None:
        raise HTTPException(404, f"machine {machine_id} not found")
    poles = newest_poles(session, machine_id, limit=limit, include_harmonics=include_harmonics, page=PAGE)
    windows = window_states(session, {p.window_id for p in poles})
    items = []
    for p in poles:
        state, run = windows.get(p.window_id, ("unknown", None))
        d = {k: getattr(p, k) for k in _POLE_FIELDS}
        d.update(t=p.t.isoformat().replace("+00:00", "Z"), state=state, run_id=run)
        items.append(d)
    runs = list_runs(session, machine_id)
    classes = session.execute(
        select(m.ReferenceClassRow).where(or_(m.ReferenceClassRow.machine_id == machine_id,
                                              m.ReferenceClassRow.machine_id.is_(None)))
    ).scalars()
    rules = session.execute(
        select(m.AlarmRule).where(m.AlarmRule.kind == "region", m.AlarmRule.enabled.is_(True),
                                  or_(m.AlarmRule.machine_id == machine_id, m.AlarmRule.machine_id.is_(None)))
    ).scalars()
    regions = []
    for r in rules:
        spec = r.spec or {}
        if isinstance(spec.get("region"), dict):
            regions.append({"rule_id": r.id, "name": r.name, "plane": spec.get("plane", "fz"),
                            "sense": spec.get("sense"), **spec["region"]})
    return {
        "machine_id": machine_id,
        "sigma": 3.0,
        "regions": regions,
        "poles": items,
        "runs": [{"id": r.id, "key": r.run_key, "state": r.state, "t_start_ns": r.t_start_ns, "t_end_ns": r.t_end_ns,
                  "rpm_min": r.rpm_min, "rpm_max": r.rpm_max} for r in runs],
        "classes": [{"name": c.name, "features": c.features, "mean": c.mean, "cov": c.cov, "n": c.n,
                     "machine_id": c.machine_id} for c in classes],
    }


@router.get("/machines/{machine_id}/live", summary="Recent window spectra and the latest orbit per point")
def live(machine_id: int, request: Request, session: SessionDep, _: Viewer) -> dict:
    machine = get_machine(session, machine_id)
    if machine is None:
        raise HTTPException(404, f"machine {machine_id} not found")
    from service.api.dashboard.live import watch_machine

    if not watch_machine(request.app, machine.site, machine.name):
        return {"available": False, "reason": "the API runs without a Zenoh session", "points": []}
    return {"available": True, "points": request.app.state.dashboard_live.snapshot(machine.site, machine.name)}


def mount(app: FastAPI, settings=None) -> None:
    """Add the dashboard routes under ``/api/v1`` and the static app at ``/`` (kept last, it is a
    catch-all). Idempotent; safe to call on an app whose factory already mounted a static ``/``."""
    if getattr(app.state, "dashboard_mounted", False):
        return
    app.state.dashboard_mounted = True
    app.include_router(router, prefix="/api/v1")
    from service.api.dashboard.windows import router as windows_router

    app.include_router(windows_router, prefix="/api/v1")
    from service.api.dashboard.live import install as install_live

    install_live(app)
    directory = (getattr(settings, "dashboard_dir", None) or STATIC_DIR) if settings is not None else STATIC_DIR
    routes = app.router.routes
    for r in [r for r in routes if isinstance(r, Mount) and r.path in ("", "/")]:
        routes.remove(r)
    app.mount("/", StaticFiles(directory=directory, html=True), name="dashboard")
