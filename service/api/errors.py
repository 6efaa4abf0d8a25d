"""Error bodies and the handlers that keep database trouble a 503, never a 500."""
from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from sqlalchemy import exc as sa_exc

log = logging.getLogger("polewatch.api")

# Errors that say the database cannot be reached or is overloaded, not that our SQL is wrong.
DB_UNAVAILABLE = (sa_exc.OperationalError, sa_exc.InterfaceError, sa_exc.DisconnectionError, sa_exc.TimeoutError)


class DatabaseUnavailable(RuntimeError):
    """Raised by the session dependency when the store cannot be opened."""


def db_unavailable_response(detail: str) -> JSONResponse:
    return JSONResponse(
        status_code=503,
        content={"detail": f"database unavailable: {detail}"},
        headers={"Retry-After": "2"},
    )


def install_error_handlers(app: FastAPI) -> None:
    async def _db_down(request: Request, exc: Exception) -> JSONResponse:
        first = str(getattr(exc, "orig", None) or exc).strip().splitlines()
        reason = first[0] if first else type(exc).__name__
        log.warning("database unavailable on %s %s: %s", request.method, request.url.path, reason)
        return db_unavailable_response(reason)

    async def _out_of_range(request: Request, exc: Exception) -> JSONResponse:
        # A query value the column type cannot hold (e.g. an id beyond BIGINT): the request is wrong.
        return JSONResponse(status_code=400, content={"detail": f"value out of range for the store: {exc}".strip()})

    for cls in (*DB_UNAVAILABLE, DatabaseUnavailable):
        app.add_exception_handler(cls, _db_down)
    for cls in (sa_exc.DataError, OverflowError):
        app.add_exception_handler(cls, _out_of_range)
