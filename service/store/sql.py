"""Dialect helpers shared by the store's writers and the alarm store."""
from __future__ import annotations

from collections.abc import Callable

from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session
from sqlalchemy.sql.expression import FromClause

_STATEMENTS: dict[tuple[str, str], object] = {}


def dialect_insert(session: Session, table):
    """INSERT with ON CONFLICT support (``on_conflict_do_*``, ``excluded``) for the session's dialect."""
    name = session.get_bind().dialect.name
    if name == "postgresql":
        return postgresql.insert(table)
    if name == "sqlite":
        return sqlite.insert(table)
    raise ValueError(f"unsupported database dialect {name!r}")


def cached_insert(session: Session, name: str, table: FromClause, build: Callable):
    """``build(dialect_insert(session, table))``, built once per (name, dialect): statements are
    immutable, and building the ON CONFLICT ``excluded`` proxies costs more than running them."""
    key = (name, session.get_bind().dialect.name)
    stmt = _STATEMENTS.get(key)
    if stmt is None:
        stmt = _STATEMENTS[key] = build(dialect_insert(session, table))
    return stmt
