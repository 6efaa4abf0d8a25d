"""Deployment tests: the PostgreSQL fixtures come from tests/pgfixture.py (registered in tests/conftest.py)."""
