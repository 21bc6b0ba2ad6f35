"""Garbage collection: orphan blobs (stored, never committed: a crash between blob and commit,
SECURITY.md 10 E2), stale uploads (their staging files), and with `scrub` a full hash of every
referenced blob (10 E8: a corrupt one is recorded and never served again).

An orphan younger than `grace` seconds is left alone: a publish may be between its blob and its
commit right now. A blob is an orphan when no version row names its sha256.
"""

from __future__ import annotations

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
        rows = {str(r.id) for r in conn.execute(sa.select(db.uploads.c.id))}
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
    with registry.db.write() as conn:  # rows whose staging file is gone (finished elsewhere, or lost)
        for upload_id in rows - set(registry.staging.ids()):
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
