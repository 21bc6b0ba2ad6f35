"""Access control: verified ages, token names and expiry, visibility, ACLs, access requests,
download licences and the hash-chained audit log (issue 14).

Revision ID: 0002
Revises: 0001
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("accounts", sa.Column("verified_age", sa.Integer, nullable=True))
    op.add_column("tokens", sa.Column("name", sa.String(64), nullable=True))
    op.add_column("tokens", sa.Column("expires_at", sa.String(32), nullable=True))
    op.add_column("packages", sa.Column("visibility", sa.String(16), nullable=False, server_default="public"))
    op.add_column("packages", sa.Column("private_role", sa.String(40), nullable=True))
    op.create_index("ix_versions_target_path", "versions", ["target_path"])
    op.create_table(
        "package_acl",
        sa.Column("package_id", sa.Integer, sa.ForeignKey("packages.id"), primary_key=True),
        sa.Column("account_id", sa.Integer, sa.ForeignKey("accounts.id"), primary_key=True),
        sa.Column("role", sa.String(16), primary_key=True),
        sa.Column("created_at", sa.String(32), nullable=False),
    )
    op.create_table(
        "access_requests",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("package_id", sa.Integer, sa.ForeignKey("packages.id"), nullable=False),
        sa.Column("account_id", sa.Integer, sa.ForeignKey("accounts.id"), nullable=False),
        sa.Column("message", sa.Text, nullable=True),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("created_at", sa.String(32), nullable=False),
        sa.Column("decided_at", sa.String(32), nullable=True),
        sa.Column("decided_by", sa.String(64), nullable=True),
        sa.UniqueConstraint("package_id", "account_id", name="uq_access_requests_package_account"),
    )
    op.create_table(
        "licences",
        sa.Column("id", sa.String(40), primary_key=True),
        sa.Column("account_id", sa.Integer, sa.ForeignKey("accounts.id"), nullable=False),
        sa.Column("version_id", sa.Integer, sa.ForeignKey("versions.id"), nullable=False),
        sa.Column("issued_at", sa.String(32), nullable=False),
        sa.Column("expires_at", sa.String(32), nullable=False),
        sa.Column("revoked_at", sa.String(32), nullable=True),
        sa.Column("revoked_by", sa.String(64), nullable=True),
    )
    op.create_index("ix_licences_account_version", "licences", ["account_id", "version_id"])
    op.create_table(
        "audit_log",
        sa.Column("seq", sa.BigInteger, primary_key=True, autoincrement=False),
        sa.Column("at", sa.String(32), nullable=False),
        sa.Column("actor", sa.String(64), nullable=True),
        sa.Column("action", sa.String(40), nullable=False),
        sa.Column("package", sa.String(140), nullable=True),
        sa.Column("version", sa.String(64), nullable=True),
        sa.Column("digest", sa.String(71), nullable=True),
        sa.Column("address", sa.String(64), nullable=True),
        sa.Column("detail", sa.Text, nullable=False),
        sa.Column("prev_hash", sa.String(64), nullable=False),
        sa.Column("hash", sa.String(64), nullable=False),
    )
    op.create_table(
        "audit_head",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=False),
        sa.Column("seq", sa.BigInteger, nullable=False),
        sa.Column("hash", sa.String(64), nullable=False),
    )


def downgrade() -> None:
    for table in ("audit_head", "audit_log", "licences", "access_requests", "package_acl"):
        op.drop_table(table)
    op.drop_index("ix_versions_target_path", "versions")
    op.drop_column("packages", "private_role")
    op.drop_column("packages", "visibility")
    op.drop_column("tokens", "expires_at")
    op.drop_column("tokens", "name")
    op.drop_column("accounts", "verified_age")
