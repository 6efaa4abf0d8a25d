"""What the API does to every request before a router sees it, and to every log line and response.

* :class:`RequestGuard` (ASGI): a request with a body to ``/api/v1`` needs a live bearer token
  before a byte of the body is read (so nobody without a token holds a megabyte per connection);
  the body must arrive within ``body_timeout_s`` (408) and within ``max_bytes`` (413); a JSON body
  with a non-finite number anywhere (``NaN``, ``Infinity``, ``1e999``) is refused with 422 naming
  the field, so no float field of any request model can receive one.
* :class:`SecurityHeaders` (ASGI): ``X-Content-Type-Options: nosniff``, ``Referrer-Policy``, and on
  everything but the OpenAPI pages a Content-Security-Policy with ``frame-ancestors 'none'``.
* :func:`install_log_redaction`: uvicorn's access and connection log lines never show a
  credential (``ticket=``/``access_token=``/``token=`` values, ``pw_...`` tokens).
"""
from __future__ import annotations

import asyncio
import json
import logging
import math
import re
import sys
from typing import Any

from sqlalchemy.exc import SQLAlchemyError
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.api.auth import lookup_token
from service.api.errors import DatabaseUnavailable

log = logging.getLogger("polewatch.api")

CSP = ("default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
       "connect-src 'self'; font-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; "
       "frame-ancestors 'none'")
# FastAPI's interactive docs load swagger-ui/redoc with inline scripts: no CSP there (they show no data).
_NO_CSP = ("/docs", "/redoc")
_BODY_METHODS = {"POST", "PUT", "PATCH", "DELETE"}

# ---------------------------------------------------------------------------------------- logs
_SECRET_QUERY = re.compile(r"(?i)([?&](?:access_token|ticket|token)=)[^&\s\"']*")
_SECRET_WORD = re.compile(r"\bpwt?_[A-Za-z0-9_\-]{20,}")


def redact(text: str) -> str:
    """``text`` with credential values replaced by ``***``."""
    return _SECRET_WORD.sub("pw_***", _SECRET_QUERY.sub(r"\1***", text))


class CredentialFilter(logging.Filter):
    """Rewrites a record's message arguments (uvicorn logs the path with its query string)."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.msg, str):
            record.msg = redact(record.msg)
        if isinstance(record.args, tuple):
            record.args = tuple(redact(a) if isinstance(a, str) else a for a in record.args)
        elif isinstance(record.args, dict):
            record.args = {k: redact(v) if isinstance(v, str) else v for k, v in record.args.items()}
        return True


def install_log_redaction() -> None:
    """Idempotent: one :class:`CredentialFilter` on uvicorn's access and error (connection) loggers."""
    for name in ("uvicorn.access", "uvicorn.error", "uvicorn"):
        logger = logging.getLogger(name)
        if not any(isinstance(f, CredentialFilter) for f in logger.filters):
            logger.addFilter(CredentialFilter())


# ---------------------------------------------------------------------------- finite numbers
class _NonFinite:
    __slots__ = ("text",)

    def __init__(self, text: str) -> None:
        self.text = text


def _parse_float(text: str) -> Any:
    v = float(text)
    return v if math.isfinite(v) else _NonFinite(text)


def first_non_finite(value: Any, path: tuple = ()) -> tuple[tuple, str] | None:
    """(path, literal) of the first non-finite number in a document parsed by :func:`parse_json`."""
    if isinstance(value, _NonFinite):
        return path, value.text
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > sys.float_info.max:
        return path, f"{str(value)[:16]}..."
    if isinstance(value, dict):
        for k, v in value.items():
            hit = first_non_finite(v, (*path, k))
            if hit:
                return hit
    elif isinstance(value, list):
        for i, v in enumerate(value):
            hit = first_non_finite(v, (*path, i))
            if hit:
                return hit
    return None


def parse_json(body: bytes) -> Any:
    """JSON with NaN/Infinity literals and overflowing numbers kept as markers (ValueError if not JSON)."""
    return json.loads(body, parse_constant=_NonFinite, parse_float=_parse_float)


# -------------------------------------------------------------------------------- middleware
async def _send_json(send: Send, status: int, content: Any, headers: list[tuple[bytes, bytes]] = ()) -> None:
    body = json.dumps(content).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                            (b"connection", b"close"), *headers]})
    await send({"type": "http.response.body", "body": body})


def _header(scope: Scope, name: bytes) -> str | None:
    for k, v in scope.get("headers", []):
        if k == name:
            return v.decode("latin-1")
    return None


def _token_ok(scope: Scope, plaintext: str) -> bool:
    """Is the bearer token live? (True when the store cannot be asked: the route then answers 503.)"""
    db = getattr(getattr(scope.get("app"), "state", None), "db", None)
    if db is None:
        return True
    try:
        with db.session() as s:
            return lookup_token(s, plaintext) is not None
    except (SQLAlchemyError, DatabaseUnavailable, OSError):  # database trouble is the route's to report (503)
        return True


class RequestGuard:
    """See the module docstring. ``max_bytes``: body limit; ``body_timeout_s``: whole body deadline."""

    def __init__(self, app: ASGIApp, max_bytes: int, body_timeout_s: float) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self.body_timeout_s = body_timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] not in _BODY_METHODS:
            await self.app(scope, receive, send)
            return
        length = _header(scope, b"content-length")
        chunked = "chunked" in (_header(scope, b"transfer-encoding") or "").lower()
        if not chunked and (length is None or length.strip() in ("", "0")):
            await self.app(scope, receive, send)
            return
        if scope["path"].startswith("/api/v1/"):
            scheme, _, value = (_header(scope, b"authorization") or "").partition(" ")
            if scheme.lower() != "bearer" or not value.strip() or not await asyncio.to_thread(_token_ok, scope, value.strip()):
                await _send_json(send, 401, {"detail": "a request body needs a valid bearer token"},
                                 [(b"www-authenticate", b"Bearer")])
                return
        try:
            if length is not None and int(length) > self.max_bytes:
                await _send_json(send, 413, {"detail": f"request body exceeds {self.max_bytes} bytes"})
                return
        except ValueError:
            await _send_json(send, 400, {"detail": "bad Content-Length"})
            return
        chunks: list[bytes] = []
        seen = 0
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.body_timeout_s
        while True:
            try:
                message = await asyncio.wait_for(receive(), max(deadline - loop.time(), 0.001))
            except TimeoutError:
                log.warning("request body to %s not complete within %.0f s: refused", scope["path"], self.body_timeout_s)
                await _send_json(send, 408, {"detail": f"request body not received within {self.body_timeout_s:g} s"})
                return
            if message["type"] != "http.request":  # the client left
                return
            chunks.append(message.get("body", b""))
            seen += len(chunks[-1])
            if seen > self.max_bytes:
                await _send_json(send, 413, {"detail": f"request body exceeds {self.max_bytes} bytes"})
                return
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        if "json" in (_header(scope, b"content-type") or "").lower():
            try:
                doc = parse_json(body)
            except (ValueError, RecursionError):
                doc = None  # not JSON: the route's validation says so (422)
            hit = first_non_finite(doc) if doc is not None else None
            if hit is not None:
                path, literal = hit
                await _send_json(send, 422, {"detail": [{
                    "type": "finite_number", "loc": ["body", *path],
                    "msg": f"Input should be a finite number ({'.'.join(map(str, path)) or 'body'})",
                    "input": literal}]})
                return
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


class SecurityHeaders:
    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        csp = not scope["path"].startswith(_NO_CSP)

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                names = {k.lower() for k, _ in headers}
                extra = [(b"x-content-type-options", b"nosniff"), (b"referrer-policy", b"no-referrer")]
                if csp:
                    extra += [(b"content-security-policy", CSP.encode()), (b"x-frame-options", b"DENY")]
                headers += [(k, v) for k, v in extra if k not in names]
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, send_with_headers)
