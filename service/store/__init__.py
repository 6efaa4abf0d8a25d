"""The pole store: SQLAlchemy models, repository functions, migrations."""
