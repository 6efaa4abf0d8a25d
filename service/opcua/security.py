"""Who may talk to the OPC UA gateway, and what they may do there.

* Transport: Basic256Sha256 with Sign or SignAndEncrypt only (no ``None`` endpoint), with the
  gateway's application certificate (``polewatch certs`` writes one; ``polewatch opcua`` makes one
  under ``var/opcua/`` when none is given).
* Users: a user name and password where the password is a PoleWatch API token and the user name
  that token's name (``polewatch token create --name``). Anonymous sessions are refused, and so is
  every other user name/password pair (there is no permissive default: ``admin`` with any password
  gets nothing). Revoked and expired tokens are refused at session activation.
* Rights: every role reads, browses and subscribes; nobody writes values, calls methods, adds or
  deletes nodes or references (:class:`ReadOnlyRuleset`). The values are the store's, and
  acknowledging an alarm stays with the REST API, where the operator's identity is checked.
"""
from __future__ import annotations

import logging

from asyncua import ua
from asyncua.crypto.permission_rules import USER_TYPES, PermissionRuleset, User, UserRole
from asyncua.server.user_managers import UserManager
from sqlalchemy.exc import SQLAlchemyError

from service.api.auth import lookup_token

log = logging.getLogger("polewatch.opcua")

SECURITY_POLICIES = [ua.SecurityPolicyType.Basic256Sha256_Sign, ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt]
# Requests that change the address space or its values: refused for every user.
_WRITES = {ua.ObjectIds.WriteRequest_Encoding_DefaultBinary, ua.ObjectIds.CallRequest_Encoding_DefaultBinary,
           ua.ObjectIds.HistoryUpdateRequest_Encoding_DefaultBinary}
_READS = frozenset(ua.NodeId(t) for t in USER_TYPES if t not in _WRITES)


class ReadOnlyRuleset(PermissionRuleset):
    """Authenticated users may read, browse and subscribe; no one may write, call, add or delete."""

    def check_validity(self, user, action_type_id, body) -> bool:
        return user is not None and user.role != UserRole.Anonymous and action_type_id in _READS


class TokenUserManager(UserManager):
    """User = API token name, password = the API token (checked against the store at each activation)."""

    def __init__(self, session_factory) -> None:
        self.session_factory = session_factory

    def get_user(self, iserver, username: str | None = None, password: str | None = None,
                 certificate=None) -> User | None:
        if not username or not password:
            return None
        try:
            with self.session_factory() as s:
                row = lookup_token(s, password)
        except (SQLAlchemyError, OSError) as exc:  # OSError: a SQLite file that cannot be opened
            log.warning("OPC UA login of %r refused: store unavailable (%s)", username, type(exc).__name__)
            return None
        if row is None or row.name != username:
            log.warning("OPC UA login refused for user %r", username)
            return None
        return User(role=UserRole.User, name=f"{row.name} ({row.role})")
