"""Bearer tokens with roles: viewer (read) < operator (ack, shelve) < engineer (rules, classes) < admin (tokens).

A token is ``pw_`` + 43 url-safe characters (256 random bits). Only its sha256 is stored; the plaintext
is returned once by :func:`create_token`.
"""
from __future__ import annotations

import hashlib
import secrets
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Annotated

from fastapi import Depends, HTTPException
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy import select
from sqlalchemy.orm import Session
from starlette.requests import HTTPConnection

from service.api.db import get_database, get_session
from service.store.models import ApiToken

ROLES = ("viewer", "operator", "engineer", "admin")
_RANK = {r: i for i, r in enumerate(ROLES)}
TOKEN_PREFIX = "pw_"


def hash_token(plaintext: str) -> str:
    return hashlib.sha256(plaintext.encode()).hexdigest()


def check_role(role: str) -> str:
    if role not in _RANK:
        raise ValueError(f"role must be one of {', '.join(ROLES)}, not {role!r}")
    return role


def create_token(session: Session, role: str, name: str) -> str:
    """Store a new token (hashed) with ``role`` and ``name``; return its plaintext, shown only now.

    The caller's session must reach an initialised store (``service.store.db.init_db``)."""
    check_role(role)
    if not name or len(name) > 128:
        raise ValueError("token name must be 1-128 characters")
    plaintext = TOKEN_PREFIX + secrets.token_urlsafe(32)
    session.add(
        ApiToken(
            name=name,
            role=role,
            token_hash=hash_token(plaintext),
            created_at=datetime.now(timezone.utc),
        )
    )
    session.commit()
    return plaintext


def lookup_token(session: Session, plaintext: str) -> ApiToken | None:
    """The live (not revoked) token with this plaintext, or None."""
    row = session.scalar(select(ApiToken).where(ApiToken.token_hash == hash_token(plaintext)))
    if row is None or row.revoked_at is not None:
        return None
    if row.expires_at is not None and row.expires_at <= datetime.now(timezone.utc):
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
        raise HTTPException(401, "unknown or revoked token", headers=_UNAUTHORIZED)
    return Principal(token_id=row.id, name=row.name, role=row.role)


def authenticate(
    session: Annotated[Session, Depends(get_session)],
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> Principal:
    return _principal(session, credentials.credentials if credentials is not None else None)


def authenticate_stream(conn: HTTPConnection, role: str = "viewer") -> Principal:
    """For SSE and WebSocket: the Authorization header, or ``?access_token=`` (browsers cannot set headers
    on EventSource/WebSocket). Uses its own short session so a long stream holds no transaction open."""
    scheme, _, value = conn.headers.get("authorization", "").partition(" ")
    plaintext = value.strip() if scheme.lower() == "bearer" else conn.query_params.get("access_token")
    with get_database(conn).session() as session:
        principal = _principal(session, plaintext)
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
