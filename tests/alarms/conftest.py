"""Alarm tests with a store reuse the store fixtures: SQLite and PostgreSQL, a fresh database each."""
from pgfixture import fresh_pg_database, fresh_pg_schema, pg_server_url  # noqa: F401  (fixtures)
from store.conftest import Session, db_url, engine  # noqa: F401  (fixtures)
