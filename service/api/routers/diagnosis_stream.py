"""Live diagnoses: Server-Sent Events (Last-Event-ID = report id) and WebSocket (issue #16).

The same machinery as the alarm streams (:mod:`service.api.streaming`) over the diagnosis reports:
report ids become visible in commit order (migration 0010), so a resumed stream misses nothing
and repeats nothing, whichever diagnoser wrote them. Same single-use tickets, same revocation.
"""
from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Header, Query, Request, WebSocket

from service.api.auth import Principal
from service.api.deps import API_PREFIX
from service.api.streaming import BATCH, Log, parse_last_event_id, sse_response, sse_viewer, ws_serve
from service.store.runs import latest_report_id, reports_after

router = APIRouter(prefix=API_PREFIX, tags=["stream"])

MachineFilter = Annotated[int | None, Query(ge=1, le=2_147_483_647, description="only this machine's diagnoses")]
CursorQuery = Annotated[int | None, Query(ge=0, le=2**63 - 1, description="resume after this report id "
                                          "(the Last-Event-ID header wins); omitted: only new diagnoses")]


def diagnosis_log(machine_id: int | None) -> Log:
    return Log("diagnosis", lambda s, cursor: reports_after(s, cursor, machine_id=machine_id, limit=BATCH),
               latest_report_id, "diagnosis")


@router.get(
    "/stream/diagnoses",
    summary="Run diagnoses as Server-Sent Events (event: diagnosis, id: report id, data: DiagnosisOut JSON)",
    description="One message per stored run diagnosis: machine, run, cause (`none` when the model explains the "
    "run), gain and summary; fetch the full report from GET /runs/{run_id}/diagnosis. Reconnect with the "
    "`Last-Event-ID` header (or `?last_event_id=`) to get exactly the diagnoses missed; `last_event_id=0` "
    "replays all. Auth, tickets, database outages and revocation as GET /stream/alarms.",
    responses={200: {"content": {"text/event-stream": {}}, "description": "an endless event stream"},
               400: {"description": "bad Last-Event-ID"}},
)
async def sse_diagnoses(
    request: Request,
    principal: Annotated[Principal, Depends(sse_viewer)],
    machine_id: MachineFilter = None,
    last_event_id: CursorQuery = None,
    last_event_id_header: Annotated[str | None, Header(alias="Last-Event-ID", max_length=32)] = None,
):
    return await sse_response(request, principal, diagnosis_log(machine_id),
                              parse_last_event_id(last_event_id_header, last_event_id))


@router.websocket("/ws/diagnoses")
async def ws_diagnoses(websocket: WebSocket, machine_id: MachineFilter = None, last_event_id: CursorQuery = None):
    """Messages: ``{"type": "diagnosis", "diagnosis": DiagnosisOut}``, ``{"type": "status", "database":
    "unavailable"}``. Resume with ``?last_event_id=<report id of the last one received>``. Token:
    Authorization header, or a single-use ``?ticket=`` from POST /stream/tickets; closed with 4401
    when the token is revoked."""
    await ws_serve(websocket, diagnosis_log(machine_id), last_event_id)
