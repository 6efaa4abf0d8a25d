"""Live alarm events: Server-Sent Events (Last-Event-ID resume) and WebSocket.

Both read the database event log (``alarm_events``, ids strictly increasing) after a cursor, so a
client that reconnects with its last id gets every event it missed exactly once, whichever process
(worker, another API replica) wrote them. A Zenoh message on ``pw/**/alarms`` or a local action wakes
the readers at once; otherwise they look every ``Settings.stream_poll_s`` seconds.

A browser opens a stream with a single-use ticket (``POST /stream/tickets``), never its token in the
URL. Each stream re-checks its token whenever it reads the log: a revoked or expired token ends it
(SSE: a final ``event: revoked``; WebSocket: close code 4401). The machinery is shared with the
diagnosis streams in :mod:`service.api.streaming`.
"""
from __future__ import annotations

import asyncio
from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Depends, Header, Query, Request, WebSocket
from pydantic import BaseModel, Field
from sqlalchemy import func, select

from service.alarms import store as alarm_store
from service.api.auth import TICKET_TTL_S, Principal, Viewer, create_ticket
from service.api.db import Database, get_database
from service.api.deps import API_PREFIX
from service.api.streaming import BATCH, Log, parse_last_event_id, sse_response, sse_viewer, ws_serve
from service.store.models import AlarmEvent

router = APIRouter(prefix=API_PREFIX, tags=["stream"])


class TicketOut(BaseModel):
    ticket: str = Field(description="pass as `?ticket=` to one SSE or WebSocket stream; single use")
    expires_at: datetime
    expires_in_s: float


MachineFilter = Annotated[int | None, Query(ge=1, le=2_147_483_647, description="only this machine's events")]
CursorQuery = Annotated[int | None, Query(ge=0, le=2**63 - 1, description="resume after this event id "
                                          "(the Last-Event-ID header wins); omitted: only new events")]
LastEventId = Annotated[str | None, Header(alias="Last-Event-ID", max_length=32)]


def alarm_log(machine_id: int | None) -> Log:
    """The alarm event log (``alarm_events``, ids in commit order: migration 0003)."""
    return Log("alarm", lambda s, cursor: alarm_store.list_events(s, after_id=cursor, machine_id=machine_id,
                                                                   limit=BATCH),
               lambda s: s.scalar(select(func.max(AlarmEvent.id))) or 0, "event")


def _new_ticket(db: Database, token_id: int) -> tuple[str, datetime]:
    with db.session() as s:
        return create_ticket(s, token_id)


@router.post("/stream/tickets", response_model=TicketOut, status_code=201,
             summary="A single-use stream ticket (60 s) for `?ticket=` on the SSE or WebSocket URL",
             description="Browsers cannot send the Authorization header on EventSource or WebSocket, and a URL "
             "ends up in logs: buy a ticket with the bearer token and put the ticket in the URL. It opens one "
             "stream within 60 s and is refused afterwards; the stream ends when the token is revoked.")
async def post_ticket(request: Request, principal: Viewer) -> TicketOut:
    ticket, expires = await asyncio.to_thread(_new_ticket, get_database(request), principal.token_id)
    return TicketOut(ticket=ticket, expires_at=expires, expires_in_s=TICKET_TTL_S)


@router.get(
    "/stream/alarms",
    summary="Alarm events as Server-Sent Events (event: alarm, id: event id, data: AlarmEventOut JSON)",
    description="Reconnect with the `Last-Event-ID` header (EventSource does it by itself) to get exactly the "
    "events missed. Browsers pass a single-use `?ticket=` from POST /stream/tickets (a token in the URL is "
    "refused). A comment line is sent while the database is unavailable; the stream carries on when it is "
    "back. When the token is revoked or expires the stream sends `event: revoked` and ends.",
    responses={200: {"content": {"text/event-stream": {}}, "description": "an endless event stream"},
               400: {"description": "bad Last-Event-ID"}},
)
async def sse_alarms(
    request: Request,
    principal: Annotated[Principal, Depends(sse_viewer)],
    machine_id: MachineFilter = None,
    last_event_id: CursorQuery = None,
    last_event_id_header: LastEventId = None,
):
    return await sse_response(request, principal, alarm_log(machine_id),
                              parse_last_event_id(last_event_id_header, last_event_id))


@router.websocket("/stream/alarms/ws")
async def ws_alarms(websocket: WebSocket, machine_id: MachineFilter = None, last_event_id: CursorQuery = None):
    """Messages: ``{"type": "alarm", "event": AlarmEventOut}``, ``{"type": "status", "database": "unavailable"}``.

    Resume with ``?last_event_id=<id of the last event received>``. Token: Authorization header, or
    a single-use ``?ticket=`` from POST /stream/tickets. Closed with code 4401 when the token is revoked."""
    await ws_serve(websocket, alarm_log(machine_id), last_event_id)
