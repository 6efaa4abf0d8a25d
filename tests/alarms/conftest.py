"""Alarm tests with a store reuse the store fixtures: SQLite and PostgreSQL, a fresh database each."""
from pgfixture import fresh_pg_database, migrated_pg_database, pg_migrated_template, pg_server_url  # noqa: F401
from store.conftest import Session, db_url, engine  # noqa: F401  (fixtures)
