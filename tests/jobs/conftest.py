"""Job tests reuse the store fixtures: SQLite and PostgreSQL, a fresh database each.

``HEAVY_DBS``: for the tests that run a diagnosis (tens of seconds each), PostgreSQL is `slow`;
the queue, alarm and API tests (where the databases differ) run on both in the fast suite."""
import pytest

from tests.helpers.store import Session, db_url, engine  # noqa: F401 (fixtures)

HEAVY_DBS = pytest.mark.parametrize(
    "db_url", ["sqlite", pytest.param("postgresql", marks=[pytest.mark.postgres, pytest.mark.slow])], indirect=True)
