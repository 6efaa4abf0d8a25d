"""Machines, their points, and the compact state per machine for SCADA polling."""
from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated

from fastapi import APIRouter, Query, Request, Response

from schemas.api import MachineList, MachineOut, MachineState, MachineStateList, PointOut
from service.api.auth import Viewer
from service.api.deps import API_PREFIX, ETAG_RESPONSES, IdPath, PresenceDep, SessionDep, etag_response, not_found
from service.api.state import machine_states
from service.store.machines import get_machine as store_get_machine
from service.store.machines import list_machines as store_list_machines
from service.store.machines import list_points

router = APIRouter(prefix=API_PREFIX, tags=["machines"])


@router.get("/machines", response_model=MachineList, responses=ETAG_RESPONSES,
            summary="List machines with their measurement points")
def list_machines(
    request: Request, session: SessionDep, _: Viewer,
    site: Annotated[str | None, Query(max_length=64, description="only this site")] = None,
    type: Annotated[str | None, Query(max_length=64, description="only this machine type")] = None,
) -> Response:
    return etag_response(request, MachineList(items=store_list_machines(session, site=site, type_=type)))


@router.get("/machines/{machine_id}", response_model=MachineOut, responses={404: {"description": "no such machine"}},
            summary="One machine")
def get_machine(machine_id: IdPath, session: SessionDep, _: Viewer) -> MachineOut:
    m = store_get_machine(session, machine_id)
    if m is None:
        raise not_found(f"machine {machine_id}")
    return m


@router.get("/machines/{machine_id}/points", response_model=list[PointOut], summary="Measurement points of a machine",
            responses={404: {"description": "no such machine"}})
def get_points(machine_id: IdPath, session: SessionDep, _: Viewer) -> list[PointOut]:
    if store_get_machine(session, machine_id) is None:
        raise not_found(f"machine {machine_id}")
    return [PointOut(id=i, name=n) for i, n in sorted(list_points(session, machine_id).items(), key=lambda p: p[1])]


@router.get("/machines/{machine_id}/state", response_model=MachineState,
            responses={**ETAG_RESPONSES, 404: {"description": "no such machine"}},
            summary="Compact state of one machine (status, worst alarm, latest f and zeta per mode, quality)")
def get_state(machine_id: IdPath, request: Request, session: SessionDep, presence: PresenceDep, _: Viewer) -> Response:
    m = store_get_machine(session, machine_id)
    if m is None:
        raise not_found(f"machine {machine_id}")
    return etag_response(request, machine_states(session, [m], presence)[0])


@router.get("/state", response_model=MachineStateList, responses=ETAG_RESPONSES,
            summary="Compact state of every machine; `since` returns only machines updated after it")
def list_states(
    request: Request, session: SessionDep, presence: PresenceDep, _: Viewer,
    site: Annotated[str | None, Query(max_length=64)] = None,
    type: Annotated[str | None, Query(max_length=64)] = None,
    since: Annotated[datetime | None, Query(description="UTC ISO-8601; the `cursor` of the previous poll")] = None,
) -> Response:
    states = machine_states(session, store_list_machines(session, site=site, type_=type), presence)
    if since is not None:
        since = since if since.tzinfo else since.replace(tzinfo=UTC)
        states = [s for s in states if s.last_update is not None and s.last_update > since]
    # The cursor is a data time (not the clock), so an unchanged fleet keeps its ETag.
    updates = [s.last_update for s in states if s.last_update is not None]
    cursor = max(updates) if updates else since
    return etag_response(request, MachineStateList(items=states, cursor=cursor))
