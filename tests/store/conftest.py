"""Store fixtures: every store test runs on SQLite and on PostgreSQL, each on a fresh database."""
from tests.helpers.store import DT, T0, Session, db_url, engine, pole, window  # noqa: F401 (fixtures, helpers)
