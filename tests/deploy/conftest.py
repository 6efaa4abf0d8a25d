from pgfixture import fresh_pg_database, migrated_pg_database, pg_migrated_template, pg_server_url  # noqa: F401
