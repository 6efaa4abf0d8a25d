"""Root of the test suite: what every area shares.

- The PostgreSQL fixtures of :mod:`tests.pgfixture` (``pg_server_url``, ``fresh_pg_database``,
  ``migrated_pg_database``, ``fresh_pg_schema``) are registered here for every area.
- A local PostgreSQL is used when it answers: with ``POLEWATCH_TEST_PG_URL`` unset and a server
  accepting ``postgres`` on 127.0.0.1:5432 (what ``.ci/run`` starts), the variable is set to it for
  the session (and the processes the tests start), so ``make test`` on such a machine runs the
  PostgreSQL tests instead of skipping them. ``POLEWATCH_TEST_PG_URL`` still overrides;
  ``POLEWATCH_TEST_PG_URL=`` (empty) turns the detection off.
- ``bus`` (:mod:`tests.helpers.bus`): a real loopback Zenoh hub and edge session pair.
"""
from __future__ import annotations

import os

pytest_plugins = ["tests.pgfixture", "tests.helpers.bus"]
ENV = "POLEWATCH_TEST_PG_URL"


def pytest_configure(config) -> None:
    if ENV in os.environ:
        return
    from tests.pgfixture import local_server_url  # after pytest_plugins, so assertions are rewritten

    url = local_server_url()
    if url is not None:
        os.environ[ENV] = url


def pytest_report_header(config) -> str:
    url = os.environ.get(ENV)
    return f"PostgreSQL tests: {url}" if url else f"PostgreSQL tests: no server ({ENV} unset, none on 127.0.0.1:5432)"
