"""Worker fast-path fixtures: pairs of fresh databases (SQLite files, or PostgreSQL copies of the
migrated template) so the batched and the per-window reference path can be compared row by row."""
from __future__ import annotations

from collections.abc import Iterator

import pytest
from sqlalchemy.engine import make_url

from service.store.db import init_db, make_engine, session_factory
from service.store.partitions import forget_partitions
from tests.pgfixture import create_database, drop_database


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def backend(request) -> str:
    return request.param


def _sessions(urls: list[str]):
    forget_partitions()
    engines = [make_engine(u) for u in urls]
    for e in engines:
        init_db(e)
    return engines, [session_factory(e) for e in engines]


@pytest.fixture
def db_pair(backend: str, request, tmp_path) -> Iterator[tuple]:
    """Two session factories on two empty, migrated databases of the same backend."""
    if backend == "sqlite":
        engines, sfs = _sessions([f"sqlite:///{tmp_path / 'a.db'}", f"sqlite:///{tmp_path / 'b.db'}"])
        yield tuple(sfs)
        for e in engines:
            e.dispose()
        return
    server = request.getfixturevalue("pg_server_url")
    template = make_url(request.getfixturevalue("pg_migrated_template")).database
    urls = [create_database(server, template=template) for _ in range(2)]
    try:
        engines, sfs = _sessions(urls)
        yield tuple(sfs)
        for e in engines:
            e.dispose()
    finally:
        for u in urls:
            drop_database(server, u)


@pytest.fixture
def db(db_pair) -> object:
    return db_pair[0]
