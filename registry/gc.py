"""Garbage collection: orphan blobs (stored, never committed: a crash between blob and commit,
SECURITY.md 10 E2), stale uploads (their staging files; an upload row with no staging file on
this node only once it has expired, as it may be in progress on another node), and with `scrub` a full hash of every
referenced blob (10 E8: a corrupt one is recorded and never served again).

An orphan younger than `grace` seconds is left alone: a publish may be between its blob and its
commit right now. A blob is an orphan when no version row names its sha256.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import time
from typing import Any

import sqlalchemy as sa

from registry import db
from registry.service import Registry

__all__ = ["collect"]


def collect(registry: Registry, *, grace: float, upload_expiry: float, scrub: bool = False) -> dict[str, Any]:
    now = time.time()
    with registry.db.read() as conn:
        referenced = {str(r.sha256) for r in conn.execute(sa.select(db.versions.c.sha256))}
    orphans = []
    for sha, mtime in list(registry.blobs.list()):
        if sha not in referenced and now - mtime >= grace:
            registry.blobs.delete(sha)
            orphans.append(sha)
    stale = []
    with registry.db.read() as conn:
        created = {str(r.id): _age(str(r.created_at), now) for r in
                   conn.execute(sa.select(db.uploads.c.id, db.uploads.c.created_at))}
    rows = set(created)
    for upload_id in registry.staging.ids():
        path = registry.staging.path(upload_id)
        try:
            idle = now - path.stat().st_mtime
        except FileNotFoundError:
            continue
        if idle >= upload_expiry or (upload_id not in rows and idle >= grace):
            with registry.db.write() as conn:
                conn.execute(sa.delete(db.uploads).where(db.uploads.c.id == upload_id))
            registry.staging.remove(upload_id)
            stale.append(upload_id)
    # Rows with no staging file here: an upload in progress on another server process with its
    # own DIR (scale-out), or one whose file was lost. Only an expired one is removed: a node's gc
    # must not end another node's upload.
    with registry.db.write() as conn:
        for upload_id in rows - set(registry.staging.ids()):
            if created[upload_id] >= upload_expiry:
                conn.execute(sa.delete(db.uploads).where(db.uploads.c.id == upload_id))
                stale.append(upload_id)
    corrupt = []
    if scrub:
        for sha in sorted(referenced):
            size = registry.blobs.size(sha)
            h = hashlib.sha256()
            if size is not None and size > 0:
                for data in registry.blobs.iter_range(sha, 0, size - 1, 1 << 20):
                    h.update(data)
            if size is None or h.hexdigest() != sha:
                registry.mark_corrupt(sha, "missing" if size is None else "sha256 differs (scrub)")
                corrupt.append(sha)
    return {"orphanBlobs": orphans, "staleUploads": sorted(set(stale)), "corruptBlobs": corrupt}


def _age(created_at: str, now: float) -> float:
    """Seconds since a row's `created_at` (`db.utcnow()` format); unparsable counts as old."""
    try:
        when = dt.datetime.strptime(created_at, "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=dt.UTC)
    except ValueError:
        return float("inf")
    return now - when.timestamp()
