"""The machinery every live stream shares (alarm events, diagnoses): follow a database log by id,
serve it as Server-Sent Events (Last-Event-ID resume) or over a WebSocket, with the single-use
stream tickets of :mod:`service.api.auth`.

A log is read with ``read(session, after_id) -> items`` (items with an ``id`` strictly increasing in
commit order, at most :data:`BATCH` of them); a client that reconnects with its last id gets every
item it missed exactly once, whichever process wrote them. The process's notifier (a Zenoh message
or a local action) wakes the readers at once; otherwise they look every ``Settings.stream_poll_s``
seconds. Each stream re-checks its token at every read: a revoked or expired token ends it (SSE: a
final ``event: revoked``; WebSocket: close code 4401).
"""
from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator, Callable, Sequence
from dataclasses import dataclass
from typing import Any

from fastapi import HTTPException, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import JSONResponse
from sqlalchemy.orm import Session
from sse_starlette.sse import EventSourceResponse, ServerSentEvent
from starlette.requests import HTTPConnection

from service.api.auth import Principal, authenticate_stream, token_live
from service.api.db import Database, get_database
from service.api.errors import DB_UNAVAILABLE, DatabaseUnavailable

log = logging.getLogger("polewatch.api.stream")

BATCH = 500
RETRY_MS = 1000  # what SSE clients wait before reconnecting
INT64_MAX = 2**63 - 1
WS_REVOKED = 4401  # WebSocket close code: the token behind the stream is revoked or expired

Reader = Callable[[Session, int], Sequence[Any]]


class Revoked(Exception):
    """The stream's token was revoked or expired while the stream was open."""


@dataclass(frozen=True)
class Log:
    """One followable log: ``name`` labels the stream (SSE event name, WebSocket message type, the
    metrics gauge), ``read`` reads after a cursor, ``latest`` is the newest id (where a stream
    without a cursor starts), ``key`` is the WebSocket message field that carries an item."""

    name: str
    read: Reader
    latest: Callable[[Session], int]
    key: str


class _Streams:
    def __init__(self) -> None:
        self.open = 0


def streams(conn: HTTPConnection, name: str) -> _Streams:
    """The open-stream counter of log ``name`` (gauge ``polewatch_<name>_streams_open``)."""
    all_ = getattr(conn.app.state, "streams", None)
    if all_ is None:
        all_ = conn.app.state.streams = {}
    st = all_.get(name)
    if st is None:
        st = all_[name] = _Streams()
        conn.app.state.metrics.gauge(f"polewatch_{name}_streams_open", f"Open SSE and WebSocket {name} streams.",
                                     lambda: st.open)
    return st


def parse_last_event_id(header: str | None, query: int | None) -> int | None:
    """The resume cursor: the Last-Event-ID header wins over the query parameter; 400 when bad."""
    if header is None or not header.strip():
        return query
    try:
        value = int(header)
        if not 0 <= value <= INT64_MAX:
            raise ValueError
    except ValueError:
        raise HTTPException(400, f"Last-Event-ID must be a non-negative event id, got {header!r}") from None
    return value


def _read(db: Database, log_: Log, cursor: int, token_id: int | None) -> Sequence[Any]:
    with db.session() as s:
        if token_id is not None and not token_live(s, token_id):
            raise Revoked
        return log_.read(s, cursor)


def _latest(db: Database, log_: Log) -> int:
    with db.session() as s:
        return log_.latest(s)


async def start_cursor(conn: HTTPConnection, log_: Log, explicit: int | None) -> int:
    return explicit if explicit is not None else await asyncio.to_thread(_latest, get_database(conn), log_)


async def follow(conn: HTTPConnection, log_: Log, cursor: int, token_id: int | None = None) -> AsyncIterator[Any]:
    """Yield item batches after ``cursor`` forever; DB outages pause it (cursor kept, ``None``
    yielded), never end it. With ``token_id`` the token is checked at every read; :class:`Revoked`
    ends the stream."""
    db: Database = get_database(conn)
    notifier = conn.app.state.notifier
    poll = conn.app.state.settings.stream_poll_s
    closing: asyncio.Event = conn.app.state.closing
    while not closing.is_set():
        wake = notifier.snapshot()
        try:
            items = await asyncio.to_thread(_read, db, log_, cursor, token_id)
        except (*DB_UNAVAILABLE, DatabaseUnavailable) as exc:
            log.warning("%s stream paused, database unavailable: %s", log_.name, exc)
            yield None
            await asyncio.sleep(poll)
            continue
        if items:
            cursor = items[-1].id
            yield items
        if len(items) < BATCH:
            await notifier.wait(poll, wake)


def sse_viewer(request: Request) -> Principal:
    """Dependency of the SSE routes: header token or ``?ticket=``, viewer role or above."""
    return authenticate_stream(request, "viewer")


async def sse_response(request: Request, principal: Principal, log_: Log, explicit: int | None) -> EventSourceResponse:
    """The SSE stream of ``log_`` after ``explicit`` (None: only new items): ``event: <name>``,
    ``id:`` the item id, ``data:`` its JSON; an opening comment names the cursor."""
    cursor = await start_cursor(request, log_, explicit)
    counter = streams(request, log_.name)

    async def gen():
        counter.open += 1
        try:
            yield ServerSentEvent(comment=f"polewatch {log_.name} stream after id {cursor}", retry=RETRY_MS)
            async for batch in follow(request, log_, cursor, principal.token_id):
                if batch is None:
                    yield ServerSentEvent(comment="database unavailable, retrying")
                    continue
                for item in batch:
                    yield ServerSentEvent(data=item.model_dump_json(), id=str(item.id), event=log_.name)
        except Revoked:
            yield ServerSentEvent(data='{"detail":"token revoked or expired"}', event="revoked", retry=60_000)
        finally:
            counter.open -= 1

    return EventSourceResponse(gen(), ping=request.app.state.settings.stream_ping_s,
                               headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})


async def ws_serve(websocket: WebSocket, log_: Log, explicit: int | None) -> None:
    """The WebSocket stream of ``log_``: messages ``{"type": <name>, <key>: item}`` and
    ``{"type": "status", "database": "unavailable"}``; closed with 4401 when the token is revoked."""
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
    counter = streams(websocket, log_.name)
    counter.open += 1
    prefix = f'{{"type":"{log_.name}","{log_.key}":'
    # The client may say nothing; a pending receive() is how a closed socket is noticed while idle.
    closed = asyncio.ensure_future(_until_closed(websocket))
    try:
        cursor = await start_cursor(websocket, log_, explicit)
        async for batch in follow(websocket, log_, cursor, principal.token_id):
            if closed.done():
                break
            if batch is None:
                await websocket.send_json({"type": "status", "database": "unavailable"})
                continue
            for item in batch:
                await websocket.send_text(prefix + item.model_dump_json() + "}")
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
