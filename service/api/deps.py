"""Shared dependencies and helpers of the routers."""
from __future__ import annotations

import hashlib
from typing import Annotated

from fastapi import Depends, HTTPException, Path, Request, Response
from pydantic import BaseModel, Field
from sqlalchemy.orm import Session
from starlette.requests import HTTPConnection

from service.api.db import get_session
from service.api.presence import Presence

SessionDep = Annotated[Session, Depends(get_session)]


def get_presence(conn: HTTPConnection) -> Presence | None:
    return conn.app.state.presence


PresenceDep = Annotated[Presence | None, Depends(get_presence)]


def etag_response(request: Request, model: BaseModel) -> Response:
    """JSON response with a strong ETag of its body; 304 when the client's If-None-Match matches.

    The tag is a hash of the body, so it changes exactly when the content does, whatever changed it.
    """
    body = model.model_dump_json().encode()
    tag = '"' + hashlib.sha256(body).hexdigest()[:32] + '"'
    inm = request.headers.get("if-none-match")
    headers = {"ETag": tag, "Cache-Control": "no-cache"}
    if inm is not None and (inm.strip() == "*" or tag in [t.strip().removeprefix("W/") for t in inm.split(",")]):
        return Response(status_code=304, headers=headers)
    return Response(body, media_type="application/json", headers=headers)


def not_found(what: str) -> HTTPException:
    return HTTPException(404, f"{what} not found")


ETAG_RESPONSES = {304: {"description": "not modified since the ETag given in If-None-Match"}}

# Store ids and mode numbers are 32-bit INTEGER columns on PostgreSQL: larger values cannot name a row.
INT32_MAX = 2_147_483_647
IdPath = Annotated[int, Path(ge=1, le=INT32_MAX, description="store id")]
IdItem = Annotated[int, Field(ge=1, le=INT32_MAX)]
ModeItem = Annotated[int, Field(ge=-INT32_MAX - 1, le=INT32_MAX)]

# Routers carry the prefix themselves so a route's own path (used as the metrics label) is the full one.
API_PREFIX = "/api/v1"
