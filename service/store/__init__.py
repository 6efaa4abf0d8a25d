"""The pole store: SQLAlchemy models, migrations, writers, the hourly rollup and the one read layer
(module map in docs/store-and-alarms.md)."""
