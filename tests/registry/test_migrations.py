"""The Alembic migrations create exactly the schema the code uses, on both databases."""

from __future__ import annotations

from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext

from registry import db as regdb


def test_migrations_match_the_tables(engine, tmp_path):
    url = engine.database or regdb.sqlite_url(tmp_path)
    database = regdb.Database(url)
    try:
        regdb.migrate(database)
        regdb.migrate(database)  # idempotent
        with database.engine.connect() as conn:
            diff = compare_metadata(MigrationContext.configure(conn, opts={"compare_type": True}), regdb.metadata)
            assert diff == []
            if database.is_sqlite:
                assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
                assert conn.exec_driver_sql("PRAGMA synchronous").scalar() == 2  # FULL
    finally:
        database.dispose()
