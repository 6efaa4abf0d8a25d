"""The store as the API sees it: one engine per app, a session per request, 503 when it is down.

The schema is created lazily on the first request that can reach the database, so an API started
while PostgreSQL is down comes up, answers 503, and recovers by itself once the database is back.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Iterator

from sqlalchemy import Engine
from sqlalchemy.orm import Session, sessionmaker
from starlette.requests import HTTPConnection

from service.api.errors import DB_UNAVAILABLE, DatabaseUnavailable
from service.store.db import init_db, make_engine


class Database:
    def __init__(self, url: str, retry_s: float = 2.0) -> None:
        self.url = url
        self.engine: Engine = make_engine(url)
        self.sessions = sessionmaker(self.engine, expire_on_commit=False)
        self._ready = False
        self._lock = threading.Lock()
        self._retry_s = retry_s
        self._next_try = 0.0
        self._last_error = ""

    def ensure_ready(self) -> None:
        """Create the store tables once; raise DatabaseUnavailable while that fails."""
        if self._ready:
            return
        with self._lock:
            if self._ready:
                return
            now = time.monotonic()
            if now < self._next_try:
                raise DatabaseUnavailable(self._last_error)
            try:
                init_db(self.engine)
            except (*DB_UNAVAILABLE, OSError) as exc:  # OSError: a SQLite file that cannot be opened
                self._next_try = now + self._retry_s
                self._last_error = str(getattr(exc, "orig", None) or exc).strip().splitlines()[0]
                raise DatabaseUnavailable(self._last_error) from exc
            self._ready = True

    def session(self) -> Session:
        self.ensure_ready()
        return self.sessions()

    def dispose(self) -> None:
        self.engine.dispose()


def get_database(conn: HTTPConnection) -> Database:
    return conn.app.state.db


def get_session(conn: HTTPConnection) -> Iterator[Session]:
    """FastAPI dependency: a session closed after the response; DB errors become 503 upstream."""
    session = get_database(conn).session()
    try:
        yield session
    finally:
        try:
            session.close()
        except DB_UNAVAILABLE:
            # The connection died under us; the 503 is already on its way. The pool drops it.
            session.invalidate()
