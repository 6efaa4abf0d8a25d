"""Error bodies and the handlers that keep database trouble a 503, never a 500.

No error body carries SQL: SQLAlchemy's messages end in the statement and its parameters, so a
body says what was wrong in the driver's first line only (:func:`reason`), and the full error goes
to the log.
"""
from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from sqlalchemy import exc as sa_exc

log = logging.getLogger("polewatch.api")

# Errors that say the database cannot be reached or is overloaded, not that our SQL is wrong.
DB_UNAVAILABLE = (sa_exc.OperationalError, sa_exc.InterfaceError, sa_exc.DisconnectionError, sa_exc.TimeoutError)


def reason(exc: BaseException) -> str:
    """The driver's own first line of ``exc`` without SQLAlchemy's statement/parameter suffix."""
    text = str(getattr(exc, "orig", None) or exc)
    first = text.split("[SQL:", 1)[0].split("(Background on this error", 1)[0].strip().splitlines()
    return first[0].strip() if first else type(exc).__name__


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
        why = reason(exc)
        log.warning("database unavailable on %s %s: %s", request.method, request.url.path, why)
        return db_unavailable_response(why)

    async def _out_of_range(request: Request, exc: Exception) -> JSONResponse:
        # A query value the column type cannot hold (e.g. an id beyond BIGINT): the request is wrong.
        log.info("value out of range on %s %s: %s", request.method, request.url.path, exc)
        return JSONResponse(status_code=400, content={"detail": f"value out of range for the store: {reason(exc)}"})

    for cls in (*DB_UNAVAILABLE, DatabaseUnavailable):
        app.add_exception_handler(cls, _db_down)
    for cls in (sa_exc.DataError, OverflowError):
        app.add_exception_handler(cls, _out_of_range)
