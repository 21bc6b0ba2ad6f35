"""The metadata database: one SQLAlchemy 2 Core schema on SQLite (embedded) or PostgreSQL.

SQLite runs in WAL mode with `synchronous=FULL` (a committed publish survives power loss when
the disk honours flushes, SECURITY.md 8) and `foreign_keys=ON`; pysqlite's own transaction
handling is switched off and `write()` opens `BEGIN IMMEDIATE`, so a writer takes the lock
before it reads (no `SQLITE_BUSY` upgrade failure under concurrency). PostgreSQL goes through
psycopg 3 (`postgresql://` is read as `postgresql+psycopg://`).

Every change to the TUF metadata starts with `lock_repository()`: an UPDATE of the one row of
`repo_lock`. On PostgreSQL it is a row lock held to commit, on SQLite the database write lock,
so two server processes sharing one database never interleave metadata updates (their
versions, snapshot and timestamp stay a single sequence).

The schema is created and upgraded only by the Alembic migrations in `registry/migrations`
(`migrate()`); the tables below are what the code reads and writes, and a test checks that
the migrations produce exactly them.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection, Engine

__all__ = ["Database", "metadata", "utcnow"]

metadata = sa.MetaData()

accounts = sa.Table(
    "accounts", metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("name", sa.String(64), nullable=False, unique=True),
    sa.Column("admin", sa.Boolean, nullable=False),
    sa.Column("created_at", sa.String(32), nullable=False),
    # an age an administrator verified (policy fact requester.verified_age); never set by the user
    sa.Column("verified_age", sa.Integer, nullable=True),
)

tokens = sa.Table(
    "tokens", metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("account_id", sa.Integer, sa.ForeignKey("accounts.id"), nullable=False),
    # SHA-256 of the token: the token itself is printed once and never stored
    sa.Column("token_sha256", sa.String(64), nullable=False, unique=True),
    sa.Column("scopes", sa.String(200), nullable=False),
    sa.Column("created_at", sa.String(32), nullable=False),
    sa.Column("revoked", sa.Boolean, nullable=False),
    sa.Column("name", sa.String(64), nullable=True),
    # UTC, utcnow() format; NULL: no expiry (the init admin token only)
    sa.Column("expires_at", sa.String(32), nullable=True),
)

signing_keys = sa.Table(
    "signing_keys", metadata,
    sa.Column("keyid", sa.String(64), primary_key=True),
    sa.Column("account_id", sa.Integer, sa.ForeignKey("accounts.id"), nullable=False),
    sa.Column("name", sa.String(64), nullable=False),
    sa.Column("public_key_pem", sa.Text, nullable=False),
    sa.Column("revoked", sa.Boolean, nullable=False),
    sa.Column("created_at", sa.String(32), nullable=False),
)

packages = sa.Table(
    "packages", metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("owner", sa.String(64), nullable=False),
    sa.Column("name", sa.String(64), nullable=False),
    sa.Column("description", sa.Text, nullable=True),
    sa.Column("created_at", sa.String(32), nullable=False),
    # public | private | gated (docs/registry.md, "Access control")
    sa.Column("visibility", sa.String(16), nullable=False, server_default="public"),
    # the delegated TUF role holding this package's targets while it is private ("p-<hex>")
    sa.Column("private_role", sa.String(40), nullable=True),
    sa.UniqueConstraint("owner", "name", name="uq_packages_owner_name"),
)

# who besides the owner may act on a package: role "maintainer" (publish, manage access) or
# "allow" (read and download a private package, download a gated one)
package_acl = sa.Table(
    "package_acl", metadata,
    sa.Column("package_id", sa.Integer, sa.ForeignKey("packages.id"), primary_key=True),
    sa.Column("account_id", sa.Integer, sa.ForeignKey("accounts.id"), primary_key=True),
    sa.Column("role", sa.String(16), primary_key=True),
    sa.Column("created_at", sa.String(32), nullable=False),
)

# requests for a gated package (Hugging Face's gated repos): pending, approved or rejected
access_requests = sa.Table(
    "access_requests", metadata,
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

# download licences (VRoid Hub's model): one account, one version, an expiry, revocable
licences = sa.Table(
    "licences", metadata,
    sa.Column("id", sa.String(40), primary_key=True),
    sa.Column("account_id", sa.Integer, sa.ForeignKey("accounts.id"), nullable=False),
    sa.Column("version_id", sa.Integer, sa.ForeignKey("versions.id"), nullable=False),
    sa.Column("issued_at", sa.String(32), nullable=False),
    sa.Column("expires_at", sa.String(32), nullable=False),
    sa.Column("revoked_at", sa.String(32), nullable=True),
    sa.Column("revoked_by", sa.String(64), nullable=True),
)
sa.Index("ix_licences_account_version", licences.c.account_id, licences.c.version_id)

# the append-only, hash-chained audit log (registry.audit); seq has no gaps
audit_log = sa.Table(
    "audit_log", metadata,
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

# the chain's head (seq and hash of the last line): deleting the last lines is detected too
audit_head = sa.Table(
    "audit_head", metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=False),
    sa.Column("seq", sa.BigInteger, nullable=False),
    sa.Column("hash", sa.String(64), nullable=False),
)

versions = sa.Table(
    "versions", metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("package_id", sa.Integer, sa.ForeignKey("packages.id"), nullable=False),
    sa.Column("version", sa.String(64), nullable=False),
    # the stored (countersigned) package: what downloads and the TUF target describe
    sa.Column("sha256", sa.String(64), nullable=False),
    sa.Column("size", sa.BigInteger, nullable=False),
    # the bytes as uploaded (before the countersignature): identical re-uploads are recognised by it
    sa.Column("upload_sha256", sa.String(64), nullable=False),
    sa.Column("upload_size", sa.BigInteger, nullable=False),
    sa.Column("published_at", sa.String(32), nullable=False),
    sa.Column("yanked", sa.Boolean, nullable=False),
    sa.Column("yank_reason", sa.Text, nullable=True),
    sa.Column("target_path", sa.String(200), nullable=False),
    # signers, metadata, lods, protected, envelope: the version object's facts, as JSON
    sa.Column("info", sa.Text, nullable=False),
    sa.UniqueConstraint("package_id", "version", name="uq_versions_package_version"),
)
sa.Index("ix_versions_sha256", versions.c.sha256)
# consistent-snapshot target URLs are looked up by path (registry.service.blob_for_target)
sa.Index("ix_versions_target_path", versions.c.target_path)

uploads = sa.Table(
    "uploads", metadata,
    sa.Column("id", sa.String(64), primary_key=True),
    sa.Column("account_id", sa.Integer, sa.ForeignKey("accounts.id"), nullable=False),
    sa.Column("owner", sa.String(64), nullable=False),
    sa.Column("name", sa.String(64), nullable=False),
    sa.Column("version", sa.String(64), nullable=False),
    sa.Column("size", sa.BigInteger, nullable=False),
    sa.Column("created_at", sa.String(32), nullable=False),
)

tuf_metadata = sa.Table(
    "tuf_metadata", metadata,
    sa.Column("role", sa.String(80), primary_key=True),
    sa.Column("version", sa.Integer, primary_key=True),
    sa.Column("data", sa.LargeBinary, nullable=False),
    sa.Column("expires", sa.String(32), nullable=False),
    sa.Column("created_at", sa.String(32), nullable=False),
)

# the highest version ever written per role (SECURITY.md 10 E9); never goes down
tuf_marks = sa.Table(
    "tuf_marks", metadata,
    sa.Column("role", sa.String(80), primary_key=True),
    sa.Column("version", sa.Integer, nullable=False),
)

repo_lock = sa.Table(
    "repo_lock", metadata,
    sa.Column("id", sa.Integer, primary_key=True),
    sa.Column("counter", sa.BigInteger, nullable=False),
)

corrupt_blobs = sa.Table(
    "corrupt_blobs", metadata,
    sa.Column("sha256", sa.String(64), primary_key=True),
    sa.Column("found_at", sa.String(32), nullable=False),
    sa.Column("detail", sa.Text, nullable=False),
)


def utcnow() -> str:
    return dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def normalise_url(url: str) -> str:
    if url.startswith("postgresql://") or url.startswith("postgres://"):
        return "postgresql+psycopg://" + url.split("://", 1)[1]
    return url


def sqlite_url(data_dir: Path) -> str:
    return f"sqlite:///{data_dir / 'registry.db'}"


class Database:
    """An engine plus the two kinds of transaction the registry uses."""

    def __init__(self, url: str) -> None:
        self.url = normalise_url(url)
        self.is_sqlite = self.url.startswith("sqlite")
        if self.is_sqlite:
            self.engine: Engine = sa.create_engine(self.url, connect_args={"timeout": 60, "check_same_thread": False})
            sa.event.listen(self.engine, "connect", _sqlite_connect)
            sa.event.listen(self.engine, "begin", _sqlite_begin)
        else:
            self.engine = sa.create_engine(self.url, pool_size=8, max_overflow=8, pool_pre_ping=True)

    @contextmanager
    def read(self) -> Iterator[Connection]:
        with self.engine.connect() as conn, conn.begin():
            yield conn

    @contextmanager
    def write(self) -> Iterator[Connection]:
        with self.engine.connect() as conn:
            conn.info["immediate"] = True
            try:
                with conn.begin():
                    yield conn
            finally:
                conn.info.pop("immediate", None)

    def dispose(self) -> None:
        self.engine.dispose()


def lock_audit(conn: Connection) -> None:
    """Serialise appends to the audit chain (SQLite: the write transaction already is)."""
    if conn.dialect.name == "postgresql":
        conn.execute(sa.text("SELECT pg_advisory_xact_lock(727366)"))


def lock_repository(conn: Connection) -> None:
    """Serialise TUF metadata updates across threads and processes (module docstring)."""
    conn.execute(sa.update(repo_lock).where(repo_lock.c.id == 1).values(counter=repo_lock.c.counter + 1))


def _sqlite_connect(dbapi_conn: Any, _record: Any) -> None:
    dbapi_conn.isolation_level = None  # BEGIN is ours (see _sqlite_begin)
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA synchronous=FULL")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA busy_timeout=60000")
    cur.close()


def _sqlite_begin(conn: Connection) -> None:
    conn.exec_driver_sql("BEGIN IMMEDIATE" if conn.info.get("immediate") else "BEGIN")


def migrate(db: Database) -> None:
    """Create or upgrade the schema to the newest Alembic revision (idempotent, concurrent-safe)."""
    from alembic import command
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(Path(__file__).parent / "migrations"))
    with db.engine.connect() as conn:
        if db.is_sqlite:
            conn.info["immediate"] = True
        else:  # two servers starting together must not both create the tables
            conn.execute(sa.text("SELECT pg_advisory_xact_lock(727365)"))
        cfg.attributes["connection"] = conn
        command.upgrade(cfg, "head")
        conn.commit()
        conn.info.pop("immediate", None)
