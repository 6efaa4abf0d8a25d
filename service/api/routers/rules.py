"""Alarm rules CRUD: read with a viewer token, write with an engineer token."""
from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Response, status

from schemas.alarms import AlarmRuleIn, AlarmRuleOut
from service.alarms import store as alarm_store
from service.api.auth import Engineer, Viewer
from service.api.deps import API_PREFIX, IdPath, SessionDep, not_found

router = APIRouter(prefix=API_PREFIX, tags=["rules"])
_404 = {404: {"description": "no such rule"}}
_422 = {422: {"description": "invalid rule, or its machine does not exist"}}


def _unknown_machine(exc: LookupError) -> HTTPException:
    return HTTPException(422, f"rule refers to a machine that does not exist: {exc}")


@router.get("/rules", response_model=list[AlarmRuleOut],
            summary="Alarm rules (those applying to a machine: its own and fleet-wide)")
def list_rules(
    session: SessionDep, _: Viewer,
    machine_id: Annotated[int | None, Query(ge=1, le=2_147_483_647)] = None,
    enabled: bool | None = None,
) -> list[AlarmRuleOut]:
    return alarm_store.list_rules(session, machine_id=machine_id, enabled=enabled)


@router.get("/rules/{rule_id}", response_model=AlarmRuleOut, responses=_404, summary="One alarm rule")
def get_rule(rule_id: IdPath, session: SessionDep, _: Viewer) -> AlarmRuleOut:
    r = alarm_store.get_rule(session, rule_id)
    if r is None:
        raise not_found(f"rule {rule_id}")
    return r


@router.post("/rules", response_model=AlarmRuleOut, status_code=status.HTTP_201_CREATED, responses=_422,
             summary="Create an alarm rule (engineer)")
def create_rule(body: AlarmRuleIn, session: SessionDep, _: Engineer) -> AlarmRuleOut:
    try:
        out = alarm_store.create_rule(session, body)
    except LookupError as exc:
        session.rollback()
        raise _unknown_machine(exc) from None
    session.commit()
    return out


@router.put("/rules/{rule_id}", response_model=AlarmRuleOut, responses={**_404, **_422},
            summary="Replace an alarm rule (engineer); its alarms keep their state, debounce restarts")
def update_rule(rule_id: IdPath, body: AlarmRuleIn, session: SessionDep, _: Engineer) -> AlarmRuleOut:
    if alarm_store.get_rule(session, rule_id) is None:
        raise not_found(f"rule {rule_id}")
    try:
        out = alarm_store.update_rule(session, rule_id, body, now=datetime.now(UTC))
    except LookupError as exc:
        session.rollback()
        raise _unknown_machine(exc) from None
    session.commit()
    return out


@router.delete("/rules/{rule_id}", status_code=status.HTTP_204_NO_CONTENT, responses=_404,
               summary="Delete a rule with its alarms and their audit trail (engineer); disable it to keep history")
def delete_rule(rule_id: IdPath, session: SessionDep, _: Engineer) -> Response:
    if not alarm_store.delete_rule(session, rule_id):
        raise not_found(f"rule {rule_id}")
    session.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)
