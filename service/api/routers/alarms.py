"""Alarms: list, active, one, acknowledge (idempotent), shelve, unshelve, service; the event log."""
from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated

from fastapi import APIRouter, Body, HTTPException, Query, Request

from schemas.alarms import AckRequest, AlarmOut, AlarmState, ServiceRequest, ShelveRequest
from schemas.api import AlarmActionResult, AlarmEventList, AlarmList
from service.alarms import store as alarm_store
from service.alarms.lifecycle import TransitionError
from service.api.auth import Engineer, Operator, Viewer
from service.api.deps import API_PREFIX, IdPath, SessionDep, not_found
from service.api.events import announce
from service.api.pages import Limit

router = APIRouter(prefix=API_PREFIX, tags=["alarms"])

MachineFilter = Annotated[int | None, Query(ge=1, le=2_147_483_647, description="only this machine")]
_404 = {404: {"description": "no such alarm"}}
_409 = {409: {"description": "the alarm's current state does not allow this action"}}


@router.get("/alarms", response_model=AlarmList, summary="Alarms, newest change first")
def list_alarms(
    session: SessionDep, _: Viewer, machine_id: MachineFilter = None,
    state: Annotated[list[AlarmState] | None, Query(description="only these ISA-18.2 states (repeatable)")] = None,
    active_only: Annotated[bool, Query(description="only states needing attention: unack, ack, rtn_unack, latched")] = False,
    limit: Limit = 1000,
) -> AlarmList:
    return AlarmList(items=alarm_store.list_alarms(session, machine_id=machine_id, states=state,
                                                   active_only=active_only, limit=limit))


@router.get("/alarms/active", response_model=AlarmList, summary="Alarms needing attention (unack, ack, rtn_unack, latched)")
def active_alarms(session: SessionDep, _: Viewer, machine_id: MachineFilter = None) -> AlarmList:
    return AlarmList(items=alarm_store.active_alarms(session, machine_id=machine_id))


@router.get("/alarms/events", response_model=AlarmEventList,
            summary="Alarm event log (audit trail) after a cursor; the REST twin of the SSE stream")
def list_events(
    session: SessionDep, _: Viewer, machine_id: MachineFilter = None,
    alarm_id: Annotated[int | None, Query(ge=1, le=2_147_483_647)] = None,
    after_id: Annotated[int, Query(ge=0, le=2**63 - 1, description="return events with id > after_id")] = 0,
    limit: Limit = 1000,
) -> AlarmEventList:
    items = alarm_store.list_events(session, after_id=after_id, machine_id=machine_id, alarm_id=alarm_id,
                                    limit=limit + 1)
    more = len(items) > limit
    items = items[:limit]
    return AlarmEventList(items=items, next_cursor=items[-1].id if more else None)


@router.get("/alarms/{alarm_id}", response_model=AlarmOut, responses=_404, summary="One alarm")
def get_alarm(alarm_id: IdPath, session: SessionDep, _: Viewer) -> AlarmOut:
    a = alarm_store.get_alarm(session, alarm_id)
    if a is None:
        raise not_found(f"alarm {alarm_id}")
    return a


def _act(request: Request, session, alarm_id: int, action) -> AlarmActionResult:
    try:
        events = action(datetime.now(UTC))
    except LookupError:
        session.rollback()
        raise not_found(f"alarm {alarm_id}") from None
    except TransitionError as exc:
        session.rollback()
        raise HTTPException(409, str(exc)) from None
    session.commit()
    announce(request, events)
    return AlarmActionResult(alarm=alarm_store.get_alarm(session, alarm_id), events=events)


@router.post("/alarms/{alarm_id}/ack", response_model=AlarmActionResult, responses={**_404, **_409},
             summary="Acknowledge (operator); idempotent: acknowledging again returns no events",
             description="Acknowledges an unacknowledged alarm, or resets a latched one. An alarm that needs no "
             "acknowledgement is left as it is (events = [])")
def ack(alarm_id: IdPath, request: Request, session: SessionDep, who: Operator,
        body: Annotated[AckRequest | None, Body()] = None) -> AlarmActionResult:
    comment = body.comment if body else None
    return _act(request, session, alarm_id,
                lambda now: alarm_store.acknowledge(session, alarm_id, user=who.name, comment=comment, now=now))


@router.post("/alarms/{alarm_id}/shelve", response_model=AlarmActionResult, responses={**_404, **_409},
             summary="Shelve for a time (operator); shelving again moves the end time")
def shelve(alarm_id: IdPath, body: ShelveRequest, request: Request, session: SessionDep, who: Operator) -> AlarmActionResult:
    return _act(request, session, alarm_id,
                lambda now: alarm_store.shelve(session, alarm_id, user=who.name, now=now, duration_s=body.duration_s,
                                               comment=body.comment))


@router.post("/alarms/{alarm_id}/unshelve", response_model=AlarmActionResult, responses={**_404, **_409},
             summary="End shelving now (operator)")
def unshelve(alarm_id: IdPath, request: Request, session: SessionDep, who: Operator,
             body: Annotated[AckRequest | None, Body()] = None) -> AlarmActionResult:
    comment = body.comment if body else None
    return _act(request, session, alarm_id,
                lambda now: alarm_store.unshelve(session, alarm_id, user=who.name, now=now, comment=comment))


@router.post("/alarms/{alarm_id}/service", response_model=AlarmActionResult, responses={**_404, **_409},
             summary="Take out of service or return to service (engineer)")
def set_service(alarm_id: IdPath, body: ServiceRequest, request: Request, session: SessionDep,
                who: Engineer) -> AlarmActionResult:
    return _act(request, session, alarm_id,
                lambda now: alarm_store.set_in_service(session, alarm_id, body.in_service, user=who.name, now=now,
                                                       comment=body.comment))
