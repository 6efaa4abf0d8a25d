"""Live alarm events: Server-Sent Events (Last-Event-ID resume) and WebSocket.

Both read the database event log (``alarm_events``, ids strictly increasing) after a cursor, so a
client that reconnects with its last id gets every event it missed exactly once, whichever process
(worker, another API replica) wrote them. A Zenoh message on ``pw/**/alarms`` or a local action wakes
the readers at once; otherwise they look every ``Settings.stream_poll_s`` seconds.

A browser opens a stream with a single-use ticket (``POST /stream/tickets``), never its token in the
URL. Each stream re-checks its token whenever it reads the log: a revoked or expired token ends it
(SSE: a final ``event: revoked``; WebSocket: close code 4401).
"""
from __future__ import annotations

import asyncio
import logging
from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Depends, Header, HTTPException, Query, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field
from sqlalchemy import func, select
from sse_starlette.sse import EventSourceResponse, ServerSentEvent
from starlette.requests import HTTPConnection

from schemas.alarms import AlarmEventOut
from service.alarms import store as alarm_store
from service.api.auth import TICKET_TTL_S, Principal, Viewer, authenticate_stream, create_ticket, token_live
from service.api.db import Database, get_database
from service.api.deps import API_PREFIX
from service.api.errors import DB_UNAVAILABLE, DatabaseUnavailable
from service.store.models import AlarmEvent

log = logging.getLogger("polewatch.api.stream")
router = APIRouter(prefix=API_PREFIX, tags=["stream"])

BATCH = 500
RETRY_MS = 1000  # what SSE clients wait before reconnecting
INT64_MAX = 2**63 - 1
WS_REVOKED = 4401  # WebSocket close code: the token behind the stream is revoked or expired


class TicketOut(BaseModel):
    ticket: str = Field(description="pass as `?ticket=` to one SSE or WebSocket stream; single use")
    expires_at: datetime
    expires_in_s: float


class Revoked(Exception):
    """The stream's token was revoked or expired while the stream was open."""

MachineFilter = Annotated[int | None, Query(ge=1, le=2_147_483_647, description="only this machine's events")]
CursorQuery = Annotated[int | None, Query(ge=0, le=2**63 - 1, description="resume after this event id "
                                          "(the Last-Event-ID header wins); omitted: only new events")]


def _latest_id(db: Database) -> int:
    with db.session() as s:
        return s.scalar(select(func.max(AlarmEvent.id))) or 0


def _after(db: Database, cursor: int, machine_id: int | None, token_id: int | None = None) -> list[AlarmEventOut]:
    with db.session() as s:
        if token_id is not None and not token_live(s, token_id):
            raise Revoked
        return alarm_store.list_events(s, after_id=cursor, machine_id=machine_id, limit=BATCH)


async def _start_cursor(db: Database, explicit: int | None) -> int:
    return explicit if explicit is not None else await asyncio.to_thread(_latest_id, db)


class _Streams:
    """Counts open streams for /metrics."""

    def __init__(self) -> None:
        self.open = 0


def streams(conn: HTTPConnection) -> _Streams:
    st = getattr(conn.app.state, "streams", None)
    if st is None:
        st = conn.app.state.streams = _Streams()
        conn.app.state.metrics.gauge("polewatch_alarm_streams_open", "Open SSE and WebSocket alarm streams.",
                                     lambda: st.open)
    return st


async def follow(conn: HTTPConnection, cursor: int, machine_id: int | None, token_id: int | None = None):
    """Yield event batches after ``cursor`` forever; DB outages pause it (cursor kept), never end it.

    With ``token_id`` the token is checked at every read; :class:`Revoked` ends the stream."""
    db: Database = get_database(conn)
    notifier = conn.app.state.notifier
    poll = conn.app.state.settings.stream_poll_s
    closing: asyncio.Event = conn.app.state.closing
    while not closing.is_set():
        wake = notifier.snapshot()
        try:
            events = await asyncio.to_thread(_after, db, cursor, machine_id, token_id)
        except (*DB_UNAVAILABLE, DatabaseUnavailable) as exc:
            log.warning("alarm stream paused, database unavailable: %s", exc)
            yield None
            await asyncio.sleep(poll)
            continue
        if events:
            cursor = events[-1].id
            yield events
        if len(events) < BATCH:
            await notifier.wait(poll, wake)


def _sse_viewer(request: Request) -> Principal:
    return authenticate_stream(request, "viewer")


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
    principal: Annotated[Principal, Depends(_sse_viewer)],
    machine_id: MachineFilter = None,
    last_event_id: CursorQuery = None,
    last_event_id_header: Annotated[str | None, Header(alias="Last-Event-ID", max_length=32)] = None,
):
    explicit = last_event_id
    if last_event_id_header is not None and last_event_id_header.strip():
        try:
            explicit = int(last_event_id_header)
            if not 0 <= explicit <= INT64_MAX:
                raise ValueError
        except ValueError:
            raise HTTPException(400, f"Last-Event-ID must be a non-negative event id, got {last_event_id_header!r}") from None
    cursor = await _start_cursor(get_database(request), explicit)
    counter = streams(request)

    async def gen():
        counter.open += 1
        try:
            yield ServerSentEvent(comment=f"polewatch alarm stream after id {cursor}", retry=RETRY_MS)
            async for batch in follow(request, cursor, machine_id, principal.token_id):
                if batch is None:
                    yield ServerSentEvent(comment="database unavailable, retrying")
                    continue
                for ev in batch:
                    yield ServerSentEvent(data=ev.model_dump_json(), id=str(ev.id), event="alarm")
        except Revoked:
            yield ServerSentEvent(data='{"detail":"token revoked or expired"}', event="revoked", retry=60_000)
        finally:
            counter.open -= 1

    return EventSourceResponse(gen(), ping=request.app.state.settings.stream_ping_s,
                               headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})


@router.websocket("/stream/alarms/ws")
async def ws_alarms(websocket: WebSocket, machine_id: MachineFilter = None, last_event_id: CursorQuery = None):
    """Messages: ``{"type": "alarm", "event": AlarmEventOut}``, ``{"type": "status", "database": "unavailable"}``.

    Resume with ``?last_event_id=<id of the last event received>``. Token: Authorization header, or
    a single-use ``?ticket=`` from POST /stream/tickets. Closed with code 4401 when the token is revoked."""
    try:
        principal = await asyncio.to_thread(authenticate_stream, websocket, "viewer")
    except HTTPException as exc:
        await websocket.send_denial_response(JSONResponse({"detail": exc.detail}, status_code=exc.status_code,
                                                          headers=exc.headers))
        return
    except (*DB_UNAVAILABLE, DatabaseUnavailable) as exc:
        await websocket.send_denial_response(JSONResponse({"detail": f"database unavailable: {exc}"}, status_code=503))
        return
    await websocket.accept()
    counter = streams(websocket)
    counter.open += 1
    cursor = await _start_cursor(get_database(websocket), last_event_id)
    # The client may say nothing; a pending receive() is how a closed socket is noticed while idle.
    closed = asyncio.ensure_future(_until_closed(websocket))
    try:
        async for batch in follow(websocket, cursor, machine_id, principal.token_id):
            if closed.done():
                break
            if batch is None:
                await websocket.send_json({"type": "status", "database": "unavailable"})
                continue
            for ev in batch:
                await websocket.send_text('{"type":"alarm","event":' + ev.model_dump_json() + "}")
    except Revoked:
        try:
            await websocket.close(code=WS_REVOKED, reason="token revoked or expired")
        except RuntimeError:  # the client left at the same moment
            pass
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        counter.open -= 1
        closed.cancel()


async def _until_closed(websocket: WebSocket) -> None:
    try:
        while (await websocket.receive())["type"] != "websocket.disconnect":
            pass
    except (WebSocketDisconnect, RuntimeError):
        return
