"""Alembic migrations of the pole store (run through :func:`service.store.db.init_db`)."""
