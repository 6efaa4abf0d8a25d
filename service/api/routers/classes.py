"""Reference classes (Gaussians over pole features) for distance rules: read (viewer), write and learn (engineer)."""
from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Query, Response, status

from schemas.api import ClassesPut
from schemas.classes import LearnClassesRequest, ReferenceClass
from service.alarms import store as alarm_store
from service.api.auth import Engineer, Viewer
from service.api.deps import API_PREFIX, SessionDep, not_found

router = APIRouter(prefix=API_PREFIX, tags=["classes"])

MachineParam = Annotated[int | None, Query(ge=1, le=2_147_483_647, description="machine; omitted: fleet-wide classes")]


@router.get("/classes", response_model=list[ReferenceClass],
            summary="Reference classes of a machine (with fleet-wide ones it does not shadow), or fleet-wide only")
def list_classes(session: SessionDep, _: Viewer, machine_id: MachineParam = None,
                 include_fleet: Annotated[bool, Query(description="with a machine: add fleet-wide classes")] = True,
                 ) -> list[ReferenceClass]:
    return alarm_store.list_classes(session, machine_id=machine_id, include_fleet=include_fleet)


@router.put("/classes", response_model=list[ReferenceClass], responses={422: {"description": "invalid class or unknown machine"}},
            summary="Insert or replace classes by (machine, name) (engineer)")
def put_classes(body: ClassesPut, session: SessionDep, _: Engineer) -> list[ReferenceClass]:
    try:
        alarm_store.save_classes(session, body.classes, machine_id=body.machine_id)
    except LookupError as exc:
        session.rollback()
        raise HTTPException(422, str(exc)) from None
    session.commit()
    return body.classes


@router.delete("/classes/{name}", status_code=status.HTTP_204_NO_CONTENT, responses={404: {"description": "no such class"}},
               summary="Delete a class (engineer)")
def delete_class(name: Annotated[str, Path(min_length=1, max_length=128)], session: SessionDep, _: Engineer,
                 machine_id: MachineParam = None) -> Response:
    if not alarm_store.delete_class(session, name, machine_id=machine_id):
        raise not_found(f"class {name!r}")
    session.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.post("/classes/learn", response_model=list[ReferenceClass],
             responses={422: {"description": "unknown machine, bad features or too few observations"}},
             summary="Learn classes from a machine's stored poles with a Gaussian mixture (engineer)")
def learn_classes(body: LearnClassesRequest, session: SessionDep, _: Engineer) -> list[ReferenceClass]:
    try:
        classes = alarm_store.learn_from_store(session, body)
    except (LookupError, ValueError) as exc:
        session.rollback()
        raise HTTPException(422, str(exc)) from None
    session.commit()
    return classes
