"""PostgreSQL for tests: a server URL, and a fresh uniquely named database per test.

Where the server comes from, in order:
1. ``POLEWATCH_TEST_PG_URL``. Then it must work: an unreachable server fails the tests instead of
   skipping them. ``tests/conftest.py`` sets it to :data:`LOCAL_URL` when that server answers and
   the variable is unset, so a machine with a local PostgreSQL (CI, a developer's) runs these tests.
2. A throwaway server started from the installed binaries (``pg_ctl``/``initdb`` on PATH or under
   /usr/lib/postgresql) via pytest-postgresql's executor, in a temporary directory, for the session.
   PostgreSQL refuses to run as root, so as root this step is skipped.
3. Otherwise the PostgreSQL tests are skipped with a message saying how to run them.

The fixtures are registered for every test area by ``tests/conftest.py`` (``pytest_plugins``): a
test or conftest just names them. The helper functions are imported as
``from tests.pgfixture import create_database, drop_database``.

``fresh_pg_database`` yields a ``postgresql+psycopg://`` URL of an empty database that is dropped
after the test (WITH (FORCE)), so parallel runs never collide; ``migrated_pg_database`` the same,
already at alembic head (copied from a per-session template, faster than migrating each time);
``fresh_pg_schema`` a URL of a fresh schema (search_path) instead of a database: the lightest on a
shared server, and what the store tests use.
"""
from __future__ import annotations

import glob
import os
import shutil
import socket
import tempfile
import time
import uuid
from collections.abc import Iterator

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url
from sqlalchemy.exc import OperationalError

ENV = "POLEWATCH_TEST_PG_URL"
LOCAL_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"


def local_server_url(url: str = LOCAL_URL, timeout_s: float = 2.0) -> str | None:
    """``url`` if a PostgreSQL server accepts it within ``timeout_s``, else None (no server, or
    it refuses the user): the quick check behind the automatic use of a local server."""
    u = make_url(url)
    try:
        with socket.create_connection((u.host or "127.0.0.1", u.port or 5432), timeout=timeout_s):
            pass
    except OSError:
        return None
    import psycopg

    try:
        with psycopg.connect(host=u.host, port=u.port, user=u.username, dbname=u.database,
                             connect_timeout=max(1, int(timeout_s))):
            return url
    except psycopg.Error:
        return None


def _find_pg_ctl() -> str | None:
    found = shutil.which("pg_ctl")
    if found:
        return found
    cands = sorted(glob.glob("/usr/lib/postgresql/*/bin/pg_ctl"))
    return cands[-1] if cands else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _admin(url: str):
    return create_engine(url, isolation_level="AUTOCOMMIT", pool_pre_ping=True)


def _admin_sql(url: str, sql: str, wait_s: float = 30.0) -> None:
    """Run one admin statement, retrying while the server restarts (a shared server may be
    restarted by someone else's test; a restart takes a few seconds)."""
    deadline = time.monotonic() + wait_s
    while True:
        eng = _admin(url)
        try:
            with eng.connect() as c:
                c.execute(text(sql))
            return
        except OperationalError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)
        finally:
            eng.dispose()


@pytest.fixture(scope="session")
def pg_server_url() -> Iterator[str]:
    """URL of a reachable PostgreSQL server (any existing database on it, used for admin work)."""
    url = os.environ.get(ENV)
    if url:
        try:
            _admin_sql(url, "SELECT 1")
        except Exception as exc:  # noqa: BLE001 (any failure to connect: fail naming the URL)
            pytest.fail(f"{ENV}={url} is set but PostgreSQL is not reachable: {exc}")
        yield url
        return
    pg_ctl = _find_pg_ctl()
    if pg_ctl is None or os.geteuid() == 0:
        why = "no pg_ctl found" if pg_ctl is None else "running as root, PostgreSQL refuses to start"
        pytest.skip(f"PostgreSQL tests skipped: set {ENV}=postgresql+psycopg://user@host:port/db "
                    f"(or run as a normal user with PostgreSQL installed); {why}")
    from pytest_postgresql.executors.proc import PostgreSQLExecutor

    tmp = tempfile.mkdtemp(prefix="polewatch-pg-")
    port = _free_port()
    ex = PostgreSQLExecutor(executable=pg_ctl, host="127.0.0.1", port=port, datadir=os.path.join(tmp, "data"),
                            unixsocketdir=tmp, logfile=os.path.join(tmp, "pg.log"), startparams="-w",
                            dbname="postgres", user="postgres")
    url = f"postgresql+psycopg://postgres@127.0.0.1:{port}/postgres"
    try:
        ex.start()
        _admin_sql(url, "SELECT 1")  # start() can return while the server is still starting up
    except Exception as exc:  # noqa: BLE001 (a server that cannot start here: skip with the reason)
        try:
            ex.stop()
        except Exception:  # noqa: BLE001 (it may never have started)
            pass
        shutil.rmtree(tmp, ignore_errors=True)
        pytest.skip(f"PostgreSQL tests skipped: could not start a throwaway server with {pg_ctl}: {exc}")
    try:
        yield url
    finally:
        ex.stop()
        shutil.rmtree(tmp, ignore_errors=True)


def create_database(server_url: str, prefix: str = "pw_test", template: str | None = None) -> str:
    """Create a uniquely named database on the server (empty, or a copy of ``template``); its URL."""
    name = f"{prefix}_{uuid.uuid4().hex[:12]}"
    _admin_sql(server_url, f'CREATE DATABASE "{name}"' + (f' TEMPLATE "{template}"' if template else ""))
    return make_url(server_url).set(database=name).render_as_string(hide_password=False)


def drop_database(server_url: str, db_url: str) -> None:
    _admin_sql(server_url, f'DROP DATABASE IF EXISTS "{make_url(db_url).database}" WITH (FORCE)')


@pytest.fixture
def fresh_pg_database(pg_server_url: str) -> Iterator[str]:
    url = create_database(pg_server_url)
    try:
        yield url
    finally:
        drop_database(pg_server_url, url)


@pytest.fixture(scope="session")
def pg_migrated_template(pg_server_url: str) -> Iterator[str]:
    """A database with the PoleWatch schema at alembic head, made once per session, to copy from."""
    from service.store.db import init_db, make_engine

    url = create_database(pg_server_url, prefix="pw_tmpl")
    try:
        eng = make_engine(url)
        init_db(eng)
        eng.dispose()  # CREATE DATABASE ... TEMPLATE needs the template without connections
        yield url
    finally:
        drop_database(pg_server_url, url)


@pytest.fixture
def migrated_pg_database(pg_server_url: str, pg_migrated_template: str) -> Iterator[str]:
    """A fresh database already at alembic head (a copy of the session's template), dropped after."""
    url = create_database(pg_server_url, template=make_url(pg_migrated_template).database)
    try:
        yield url
    finally:
        drop_database(pg_server_url, url)


@pytest.fixture
def fresh_pg_schema(pg_server_url: str) -> Iterator[str]:
    """A URL whose connections live in a fresh, uniquely named schema (``search_path``), dropped
    after the test. Lighter than a database per test on a shared server: DROP DATABASE forces a
    checkpoint, DROP SCHEMA does not."""
    name = f"pw_test_{uuid.uuid4().hex[:12]}"
    _admin_sql(pg_server_url, f'CREATE SCHEMA "{name}"')
    try:
        url = make_url(pg_server_url).update_query_dict({"options": f"-csearch_path={name}"})
        yield url.render_as_string(hide_password=False)
    finally:
        _admin_sql(pg_server_url, f'DROP SCHEMA IF EXISTS "{name}" CASCADE')
