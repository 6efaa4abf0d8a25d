"""Engines, schema migration and sessions.

    engine = make_engine("sqlite:///var/polewatch.db")   # or "postgresql+psycopg://user@host/db"
    init_db(engine)                                      # alembic upgrade head
    Session = session_factory(engine)
"""
from __future__ import annotations

import fcntl
import threading
from contextlib import contextmanager
from pathlib import Path

from alembic import command
from alembic.config import Config
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.orm import Session, sessionmaker

MIGRATIONS = Path(__file__).resolve().parent / "migrations"
SQLITE_BUSY_TIMEOUT_MS = 30_000
MIGRATION_LOCK = 0x706F6C6577  # "polew": advisory lock key of init_db
_MIGRATE_THREAD_LOCK = threading.Lock()


def make_engine(url: str, **kwargs) -> Engine:
    """An engine for ``url``: SQLite (WAL, foreign keys, busy timeout) or PostgreSQL via psycopg 3.

    ``postgresql://`` and ``postgres://`` URLs are mapped to the psycopg 3 driver.
    """
    if not isinstance(url, str) or not url:
        raise ValueError(f"database url must be a non-empty string, got {url!r}")
    if url.startswith("postgres://"):
        url = "postgresql+psycopg://" + url[len("postgres://") :]
    elif url.startswith("postgresql://"):
        url = "postgresql+psycopg://" + url[len("postgresql://") :]
    if url.startswith("sqlite"):
        if url not in ("sqlite://", "sqlite:///:memory:"):
            path = url.split(":///", 1)[-1].split("?", 1)[0]
            if path:
                Path(path).parent.mkdir(parents=True, exist_ok=True)
        kwargs.setdefault("connect_args", {}).setdefault("timeout", SQLITE_BUSY_TIMEOUT_MS / 1000)
        engine = create_engine(url, **kwargs)

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_conn, _record) -> None:
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
            cur.execute("PRAGMA synchronous=NORMAL")  # safe with WAL; a crash loses at most the last commits
            cur.close()

        return engine
    if url.startswith("postgresql+psycopg://"):
        kwargs.setdefault("pool_pre_ping", True)
        engine = create_engine(url, **kwargs)

        @event.listens_for(engine, "connect")
        def _pg_settings(dbapi_conn, _record) -> None:
            # Pole queries are short; JIT compilation alone cost ~40 ms per query at 10^7 rows.
            with dbapi_conn.cursor() as cur:
                cur.execute("SET jit = off")
            dbapi_conn.commit()

        return engine
    raise ValueError(f"unsupported database url {url.split('://')[0]!r}: use sqlite:/// or postgresql+psycopg://")


def alembic_config(engine: Engine) -> Config:
    """An alembic Config pointing at the packaged migrations, no alembic.ini needed."""
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    # configparser interpolates '%': URL-encoded characters must be doubled.
    cfg.set_main_option("sqlalchemy.url", engine.url.render_as_string(hide_password=False).replace("%", "%%"))
    return cfg


@contextmanager
def _sqlite_file_lock(engine: Engine):
    """An exclusive lock on ``<db file>.migrate-lock`` (no-op for in-memory databases)."""
    path = engine.url.database
    if not path or path == ":memory:":
        yield
        return
    try:
        fh = open(f"{path}.migrate-lock", "a")
    except OSError:
        # The directory is unusable: let SQLite itself report it (as an OperationalError the
        # callers already handle) instead of failing here with another kind of error.
        yield
        return
    with fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def init_db(engine: Engine, revision: str = "head") -> None:
    """Bring the schema to ``revision`` (alembic upgrade) on ``engine``.

    Safe to call from many processes and threads at once (workers and API replicas starting
    together): the first migrates, the others wait and then find the schema at ``revision``.
    """
    cfg = alembic_config(engine)
    # alembic's migration context is process-global: one migration per process at a time.
    with _MIGRATE_THREAD_LOCK:
        if engine.dialect.name == "sqlite":
            with _sqlite_file_lock(engine), engine.begin() as conn:
                cfg.attributes["connection"] = conn
                command.upgrade(cfg, revision)
            return
        with engine.begin() as conn:
            conn.exec_driver_sql(f"SELECT pg_advisory_xact_lock({MIGRATION_LOCK})")
            cfg.attributes["connection"] = conn
            command.upgrade(cfg, revision)


def session_factory(engine: Engine) -> sessionmaker[Session]:
    """Sessions that keep attribute values after commit (handy for returning rows from the API)."""
    return sessionmaker(bind=engine, expire_on_commit=False)
