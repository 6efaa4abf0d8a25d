"""A machine's first-principle model: read (viewer), bind a new version (engineer), the versions (audit)."""
from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from fastapi import APIRouter, HTTPException

from schemas.models import MachineModelIn, MachineModelOut, MachineModelVersions
from service.api.auth import Engineer, Viewer
from service.api.deps import API_PREFIX, IdPath, SessionDep, not_found
from service.store import machine_models as mm
from service.store import models as m

router = APIRouter(prefix=API_PREFIX, tags=["models"])
_404: dict[int | str, dict[str, Any]] = {404: {"description": "no such machine, or no model bound to it"}}
_422: dict[int | str, dict[str, Any]] = {422: {
    "description": "invalid model: unknown rig, a rig TOML the physics loader refuses (the detail names the problem), "
                   "or runs that are not this machine's"}}


def _machine(session, machine_id: int) -> None:
    if session.get(m.Machine, machine_id) is None:
        raise not_found(f"machine {machine_id}")


@router.get("/machines/{machine_id}/model", response_model=MachineModelOut, responses=_404,
            summary="The machine's active model (rig, baseline calibration)")
def get_model(machine_id: IdPath, session: SessionDep, _: Viewer) -> MachineModelOut:
    _machine(session, machine_id)
    row = mm.active_model(session, machine_id)
    if row is None:
        raise not_found(f"model of machine {machine_id} (none bound: PUT one)")
    return mm.model_out(row)


@router.get("/machines/{machine_id}/model/versions", response_model=MachineModelVersions, responses=_404,
            summary="Every version of the machine's model, newest first: who bound it, when, why")
def list_versions(machine_id: IdPath, session: SessionDep, _: Viewer) -> MachineModelVersions:
    _machine(session, machine_id)
    return MachineModelVersions(machine_id=machine_id, items=[mm.model_out(r) for r in mm.list_versions(session, machine_id)])


@router.put("/machines/{machine_id}/model", response_model=MachineModelOut, responses={**_404, **_422},
            summary="Bind a model to the machine (engineer): a shipped rig or a rig TOML; a new active version")
def put_model(machine_id: IdPath, body: MachineModelIn, session: SessionDep, who: Engineer) -> MachineModelOut:
    rig = body.rig
    if body.rig_toml is not None:
        from service.jobs.rigs import check_rig_toml

        try:  # builds the FE model (~1-2 s; a sync route runs in the thread pool, not on the event loop)
            parsed = check_rig_toml(body.rig_toml)
        except ValueError as exc:
            raise HTTPException(422, str(exc)) from None
        rig = parsed.name[:128]
    _machine(session, machine_id)
    try:
        row = mm.bind_model(session, machine_id, rig=str(rig), rig_toml=body.rig_toml, created_by=who.name,
                            comment=body.comment, baseline_runs=body.baseline_runs,
                            reference_run_id=body.reference_run_id, probe_angles_deg=body.probe_angles_deg,
                            now=datetime.now(UTC))
    except LookupError as exc:
        session.rollback()
        raise HTTPException(422, str(exc)) from None
    session.commit()
    return mm.model_out(row)
