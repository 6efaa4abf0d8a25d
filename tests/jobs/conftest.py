"""Job tests reuse the store fixtures: SQLite and PostgreSQL, a fresh database each."""
from tests.helpers.store import Session, db_url, engine  # noqa: F401 (fixtures)
