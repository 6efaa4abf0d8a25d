"""Bearer tokens with roles: viewer (read) < operator (ack, shelve) < engineer (rules, classes) < admin (tokens).

A token is ``pw_`` + 43 url-safe characters (256 random bits). Only its sha256 is stored; the plaintext
is returned once by :func:`create_token`. A token may expire (``expires_at``); its ``last_used_at`` is
written at most once a minute (:data:`LAST_USED_EVERY_S`), so reads stay reads.

Streams (SSE, WebSocket) opened by a browser cannot send headers, and a URL ends up in access logs,
proxies and history; so a URL never carries a token: the client buys a stream ticket with its token
(``pwt_`` + 43 characters, single use, :data:`TICKET_TTL_S` seconds, stored hashed) and opens the
stream with ``?ticket=``. A stream ends when its token is revoked or expires (:func:`token_live`).
"""
from __future__ import annotations

import hashlib
import logging
import secrets
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Annotated

from fastapi import Depends, HTTPException
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy import delete, or_, select, update
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session
from starlette.requests import HTTPConnection

from service.api.db import get_database, get_session
from service.store.models import ApiToken, StreamTicket

log = logging.getLogger("polewatch.api.auth")

ROLES = ("viewer", "operator", "engineer", "admin")
_RANK = {r: i for i, r in enumerate(ROLES)}
TOKEN_PREFIX = "pw_"
TICKET_PREFIX = "pwt_"
TICKET_TTL_S = 60.0
LAST_USED_EVERY_S = 60.0
MAX_EXPIRES_IN_S = 10 * 365 * 86400.0


def hash_token(plaintext: str) -> str:
    return hashlib.sha256(plaintext.encode()).hexdigest()


def check_role(role: str) -> str:
    if role not in _RANK:
        raise ValueError(f"role must be one of {', '.join(ROLES)}, not {role!r}")
    return role


def create_token(session: Session, role: str, name: str, expires_in_s: float | None = None) -> str:
    """Store a new token (hashed) with ``role`` and ``name``; return its plaintext, shown only now.

    ``expires_in_s``: the token is refused that many seconds from now (None: until revoked).
    The caller's session must reach an initialised store (``service.store.db.init_db``)."""
    check_role(role)
    if not name or len(name) > 128:
        raise ValueError("token name must be 1-128 characters")
    if expires_in_s is not None and not (0 < expires_in_s <= MAX_EXPIRES_IN_S):
        raise ValueError(f"expiry must be more than 0 s and at most {MAX_EXPIRES_IN_S:.0f} s (10 years)")
    plaintext = TOKEN_PREFIX + secrets.token_urlsafe(32)
    now = datetime.now(UTC)
    session.add(
        ApiToken(
            name=name,
            role=role,
            token_hash=hash_token(plaintext),
            created_at=now,
            expires_at=None if expires_in_s is None else now + timedelta(seconds=expires_in_s),
        )
    )
    session.commit()
    return plaintext


def lookup_token(session: Session, plaintext: str) -> ApiToken | None:
    """The live (not revoked) token with this plaintext, or None."""
    row = session.scalar(select(ApiToken).where(ApiToken.token_hash == hash_token(plaintext)))
    if row is None or row.revoked_at is not None:
        return None
    if row.expires_at is not None and row.expires_at <= datetime.now(UTC):
        return None
    return row


def parse_duration(text: str) -> float:
    """'90' or '90s', '15m', '12h', '30d' -> seconds (for ``--expires-in``)."""
    units = {"s": 1.0, "m": 60.0, "h": 3600.0, "d": 86400.0}
    t = text.strip().lower()
    scale = units.get(t[-1:], None)
    number = t[:-1] if scale is not None else t
    try:
        value = float(number) * (scale or 1.0)
    except ValueError:
        raise ValueError(f"a duration is a number with s, m, h or d, e.g. 30d, not {text!r}") from None
    if not (0 < value <= MAX_EXPIRES_IN_S):
        raise ValueError(f"a duration must be more than 0 s and at most 10 years, not {text!r}")
    return value


def token_live(session: Session, token_id: int) -> bool:
    """Is the token with this id neither revoked nor expired (now)?"""
    row = session.get(ApiToken, token_id, populate_existing=True)
    now = datetime.now(UTC)
    return row is not None and row.revoked_at is None and (row.expires_at is None or row.expires_at > now)


def touch_last_used(session: Session, row: ApiToken) -> None:
    """Write ``last_used_at`` when it is unset or older than :data:`LAST_USED_EVERY_S` (never fails a request)."""
    now = datetime.now(UTC)
    if row.last_used_at is not None and (now - row.last_used_at).total_seconds() < LAST_USED_EVERY_S:
        return
    cutoff = now - timedelta(seconds=LAST_USED_EVERY_S)
    try:
        session.execute(update(ApiToken).where(ApiToken.id == row.id).where(
            or_(ApiToken.last_used_at.is_(None), ApiToken.last_used_at < cutoff)).values(last_used_at=now))
        session.commit()
    except SQLAlchemyError as exc:  # a busy SQLite file or a read-only replica: the request goes on
        session.rollback()
        log.warning("last_used_at of token %s not written: %s", row.id, type(exc).__name__)


def create_ticket(session: Session, token_id: int) -> tuple[str, datetime]:
    """A single-use stream ticket for the token ``token_id``; returns (plaintext, expiry)."""
    now = datetime.now(UTC)
    plaintext = TICKET_PREFIX + secrets.token_urlsafe(32)
    expires = now + timedelta(seconds=TICKET_TTL_S)
    # tickets are worthless once expired: drop the old ones as new ones are made
    session.execute(delete(StreamTicket).where(StreamTicket.expires_at < now - timedelta(hours=1)))
    session.add(StreamTicket(ticket_hash=hash_token(plaintext), token_id=token_id, created_at=now, expires_at=expires))
    session.commit()
    return plaintext, expires


def redeem_ticket(session: Session, plaintext: str) -> ApiToken | None:
    """The live token behind an unused, unexpired ticket, which is used up now (atomic: one winner)."""
    now = datetime.now(UTC)
    th = hash_token(plaintext)
    res = session.execute(update(StreamTicket).where(StreamTicket.ticket_hash == th, StreamTicket.used_at.is_(None),
                                                     StreamTicket.expires_at > now).values(used_at=now))
    session.commit()
    if res.rowcount != 1:
        return None
    token_id = session.scalar(select(StreamTicket.token_id).where(StreamTicket.ticket_hash == th))
    row = session.get(ApiToken, token_id)
    if row is None or not token_live(session, row.id):
        return None
    return row


@dataclass(frozen=True)
class Principal:
    token_id: int
    name: str
    role: str

    def can(self, role: str) -> bool:
        return _RANK[self.role] >= _RANK[role]


_bearer = HTTPBearer(auto_error=False, description="`Authorization: Bearer pw_...` (see `polewatch token create`)")
_UNAUTHORIZED = {"WWW-Authenticate": "Bearer"}


def _principal(session: Session, plaintext: str | None) -> Principal:
    if not plaintext:
        raise HTTPException(401, "missing bearer token", headers=_UNAUTHORIZED)
    row = lookup_token(session, plaintext)
    if row is None:
        raise HTTPException(401, "unknown, expired or revoked token", headers=_UNAUTHORIZED)
    touch_last_used(session, row)
    return Principal(token_id=row.id, name=row.name, role=row.role)


def authenticate(
    session: Annotated[Session, Depends(get_session)],
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> Principal:
    return _principal(session, credentials.credentials if credentials is not None else None)


def authenticate_stream(conn: HTTPConnection, role: str = "viewer") -> Principal:
    """For SSE and WebSocket: the Authorization header, or ``?ticket=`` from POST /api/v1/stream/tickets
    (browsers cannot set headers on EventSource/WebSocket). A token in the URL is refused, so it is never
    logged. Uses its own short session so a long stream holds no transaction open."""
    scheme, _, value = conn.headers.get("authorization", "").partition(" ")
    if "access_token" in conn.query_params:
        raise HTTPException(401, "tokens are not accepted in URLs: get a single-use ticket from "
                            "POST /api/v1/stream/tickets and pass ?ticket=", headers=_UNAUTHORIZED)
    ticket = conn.query_params.get("ticket")
    with get_database(conn).session() as session:
        if scheme.lower() == "bearer" or not ticket:
            principal = _principal(session, value.strip() if scheme.lower() == "bearer" else None)
        else:
            row = redeem_ticket(session, ticket)
            if row is None:
                raise HTTPException(401, "unknown, used or expired stream ticket", headers=_UNAUTHORIZED)
            touch_last_used(session, row)
            principal = Principal(token_id=row.id, name=row.name, role=row.role)
    if not principal.can(role):
        raise HTTPException(403, f"role {principal.role!r} may not do this; needs {role!r} or above")
    return principal


def require(role: str):
    """Dependency: an authenticated principal whose role is at least ``role`` (403 otherwise)."""
    check_role(role)

    def _dep(principal: Annotated[Principal, Depends(authenticate)]) -> Principal:
        if not principal.can(role):
            raise HTTPException(403, f"role {principal.role!r} may not do this; needs {role!r} or above")
        return principal

    _dep.__name__ = f"require_{role}"
    return _dep


Viewer = Annotated[Principal, Depends(require("viewer"))]
Operator = Annotated[Principal, Depends(require("operator"))]
Engineer = Annotated[Principal, Depends(require("engineer"))]
Admin = Annotated[Principal, Depends(require("admin"))]
