"""Alembic environment: runs on the connection `registry.migrate` hands over (no ini file)."""

from __future__ import annotations

from alembic import context

from registry.db import metadata

connection = context.config.attributes["connection"]
context.configure(connection=connection, target_metadata=metadata, compare_type=True)
with context.begin_transaction():
    context.run_migrations()
