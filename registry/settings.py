"""Where a registry keeps its state and which bounds it enforces."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from arfsec import DEFAULT_LIMITS, Limits
from registry.tufrepo import Expiry

__all__ = ["Settings"]


@dataclass(frozen=True)
class Settings:
    data_dir: Path
    database_url: str | None = None  # default: SQLite at DATA/registry.db
    blobs_url: str | None = None  # default: files under DATA/blobs
    name: str = "arfsec registry"
    limits: Limits = DEFAULT_LIMITS
    expiry: Expiry = field(default_factory=Expiry)
    # presigned download URLs (S3 backend) live this long: enough to start a download
    presign_seconds: int = 60
    # how often the refresh job looks at the timestamp (it re-signs when half its life is gone)
    refresh_interval: float = 300.0
    # uploads untouched this long are removed by `arf registry gc`
    upload_expiry: float = 24 * 3600.0
    # orphan blobs younger than this are left alone by gc (a publish may be about to commit them)
    orphan_grace: float = 3600.0
    # the policy every read is decided by (None: arfsec's default policy, arfsec/policy/default.toml)
    policy_file: Path | None = None
    # self-service sign-up (POST /api/v1/signup); off unless the operator turns it on
    allow_signup: bool = False
    # abuse limits (registry.ratelimit): requests per minute per address and per token, and
    # failed authentications per minute per address (then every request from it waits)
    rate_per_address: int = 6000
    rate_per_token: int = 6000
    auth_failures_per_minute: int = 30

    @property
    def keys_dir(self) -> Path:
        return self.data_dir / "keys"

    @property
    def staging_dir(self) -> Path:
        return self.data_dir / "uploads"

    @property
    def marks_file(self) -> Path:
        return self.data_dir / "tuf-marks.json"

    @property
    def effective_database_url(self) -> str:
        from registry.db import sqlite_url

        return self.database_url or sqlite_url(self.data_dir)
