"""The signed index: a TUF repository built and signed with python-tuf's `tuf.api.metadata`.

Layout (docs/registry.md, "TUF layout"; docs/format-decisions.md):
- `root` (keys and thresholds of every top-level role; signed once at init by the root keys,
  which may then be kept offline), `targets` (top-level: it lists no target itself and
  delegates every path to succinct hashed bins, TAP 15 `SuccinctRoles`, `bins-000`..`bins-7ff`
  for the default 11 bits), `snapshot` (the version of `targets` and of every bin), `timestamp` (the
  version, length and sha256 of the current snapshot). `consistent_snapshot` is true: every
  version of every role stays addressable as `V.role.json`, targets as `<sha256>.<base>`.
- A package version `OWNER/NAME@VERSION` is the target `OWNER/NAME/VERSION.arf`: the stored,
  countersigned bytes' length and sha256, and the `arfsec` custom field (signers, the
  registry's key id, the envelope entry's sha256 for partial pulls, and every LOD's entries).

Every update runs inside the caller's database transaction, after `lock_repository()`, so a
publish commits its version row and the metadata that names it together, or neither; two
server processes never interleave (their writes queue on the lock). Each update:
1. checks that the newest stored version of each role is not below its high-water mark (the
   `tuf_marks` table and the node's `tuf-marks.json`); below means a restored backup, and the
   update is refused (`METADATA_ROLLBACK`, SECURITY.md 10 E9) rather than publishing versions
   that clients who saw newer ones would reject as a rollback;
2. writes the changed bins with version + 1, then snapshot + 1, then timestamp + 1;
3. raises the marks. The node file is rewritten after the commit (`after_commit`).
The refresh job re-signs timestamp (and snapshot, and any bin) when less than half of its
lifetime is left, through the same steps.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import threading
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from securesystemslib.signer import Signer
from sqlalchemy.engine import Connection
from tuf.api.metadata import (
    DelegatedRole,
    Delegations,
    Metadata,
    MetaFile,
    Root,
    Snapshot,
    SuccinctRoles,
    TargetFile,
    Targets,
    Timestamp,
)
from tuf.api.serialization.json import JSONSerializer

from registry import db
from registry._fs import write_durable
from registry.errors import RegistryError
from registry.keys import RepoKeys

__all__ = ["DEFAULT_BIN_BITS", "KEYRELEASE_TARGET", "Expiry", "TufRepository", "target_path"]

BIN_PREFIX = "bins"
#: `arf registry init --bin-bits` default: 2,048 bins (docs/registry.md, "Choosing --bin-bits").
DEFAULT_BIN_BITS = 11
#: the registry's key-release public key as a target (no owner name starts with `_`; A7 in
#: docs/format-decisions.md): its custom field `arfsec.keyRelease` is what `arf protect --registry` trusts
KEYRELEASE_TARGET = "_registry/keyrelease.pem"
PRIVATE_PREFIX = "p-"  # a private package's delegated role (registry.access; docs/format-decisions.md)
logger = logging.getLogger("registry")
_SERIALIZER = JSONSerializer(compact=True)


def target_path(owner: str, name: str, version: str) -> str:
    return f"{owner}/{name}/{version}.arf"


@dataclass(frozen=True)
class Expiry:
    """Lifetimes in seconds. Timestamp is short (PEP 458 uses one day): it bounds how long a
    frozen mirror can go unnoticed; the refresh job keeps it fresh."""

    root: int = 365 * 86400
    targets: int = 365 * 86400
    bins: int = 365 * 86400
    snapshot: int = 7 * 86400
    timestamp: int = 86400

    def of(self, role: str) -> int:
        kind = BIN_PREFIX if role.startswith((BIN_PREFIX + "-", PRIVATE_PREFIX)) else role
        return int(getattr(self, kind))


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC).replace(microsecond=0)


@dataclass
class _Pending:
    """What one update changed: role -> (version, bytes, expires)."""

    written: dict[str, tuple[int, bytes, dt.datetime]] = field(default_factory=dict)


class TufRepository:
    """Reads and writes the TUF metadata kept in the `tuf_metadata` table."""

    def __init__(self, keys: RepoKeys, marks_file: Path, expiry: Expiry = Expiry()) -> None:
        self.keys = keys
        self.marks_file = marks_file
        self.expiry = expiry
        self._marks_lock = threading.Lock()

    # --- creation ------------------------------------------------------------------------

    def initialise(self, conn: Connection, *, bit_length: int, root_threshold: int) -> None:
        """Version 1 of every role, signed; only `arf registry init` calls this."""
        now = _now()
        root = Root(expires=now + dt.timedelta(seconds=self.expiry.root), consistent_snapshot=True)
        for signer in self.keys.root:
            root.add_key(signer.public_key, Root.type)
        root.roles[Root.type].threshold = root_threshold
        for role in (Targets.type, Snapshot.type, Timestamp.type):
            root.add_key(self.keys.online[role].public_key, role)
        root_md = Metadata(root)
        for signer in self.keys.root:
            root_md.sign(signer, append=True)
        pending = _Pending()
        self._put(pending, Root.type, root_md, signers=())
        bins_key = self.keys.online["bins"].public_key
        succinct = SuccinctRoles([bins_key.keyid], 1, bit_length, BIN_PREFIX)
        targets = Targets(expires=now + dt.timedelta(seconds=self.expiry.targets))
        targets.delegations = Delegations(keys={bins_key.keyid: bins_key}, succinct_roles=succinct)
        self._put(pending, Targets.type, Metadata(targets), signers=(self.keys.online["targets"],))
        snapshot = Snapshot(expires=now + dt.timedelta(seconds=self.expiry.snapshot))
        snapshot.meta = {"targets.json": MetaFile(1)}
        for name in succinct.get_roles():
            md = Metadata(Targets(expires=now + dt.timedelta(seconds=self.expiry.bins)))
            self._put(pending, name, md, signers=(self.keys.online["bins"],))
            snapshot.meta[f"{name}.json"] = MetaFile(1)
        snapshot_bytes = self._put(pending, Snapshot.type, Metadata(snapshot), signers=(self.keys.online["snapshot"],))
        timestamp = Timestamp(expires=now + dt.timedelta(seconds=self.expiry.timestamp),
                              snapshot_meta=self._snapshot_meta(1, snapshot_bytes))
        self._put(pending, Timestamp.type, Metadata(timestamp), signers=(self.keys.online["timestamp"],))
        self._store(conn, pending)

    # --- reads ---------------------------------------------------------------------------

    @staticmethod
    def latest(conn: Connection, role: str) -> tuple[int, bytes] | None:
        t = db.tuf_metadata
        row = conn.execute(sa.select(t.c.version, t.c.data).where(t.c.role == role)
                           .order_by(t.c.version.desc()).limit(1)).first()
        return (int(row.version), bytes(row.data)) if row else None

    @staticmethod
    def get(conn: Connection, role: str, version: int) -> bytes | None:
        t = db.tuf_metadata
        row = conn.execute(sa.select(t.c.data).where(t.c.role == role, t.c.version == version)).first()
        return bytes(row.data) if row else None

    def succinct(self, conn: Connection) -> SuccinctRoles:
        latest = self.latest(conn, Targets.type)
        assert latest is not None, "repository not initialised"
        md = Metadata[Targets].from_bytes(latest[1])
        assert md.signed.delegations is not None and md.signed.delegations.succinct_roles is not None
        return md.signed.delegations.succinct_roles

    def find_target(self, conn: Connection, path: str) -> TargetFile | None:
        """The newest signed target `path` in the bin it hashes to (public targets only)."""
        md = self._load(conn, self.succinct(conn).get_role_for_target(path), Targets)
        target: TargetFile | None = md.signed.targets.get(path)
        return target

    # --- updates (inside the caller's transaction, after lock_repository) -----------------

    def add_targets(self, conn: Connection, targets: Iterable[tuple[str, TargetFile]]) -> dict[str, int]:
        """Add or replace targets; returns the new version of each role written."""
        self.check_marks(conn)
        succinct = self.succinct(conn)
        by_bin: dict[str, list[tuple[str, TargetFile]]] = {}
        for path, tf in targets:
            by_bin.setdefault(succinct.get_role_for_target(path), []).append((path, tf))
        pending = _Pending()
        now = _now()
        for name, items in sorted(by_bin.items()):
            md = self._load(conn, name, Targets)
            for path, tf in items:
                md.signed.targets[path] = tf
            self._bump(md, now, name)
            self._put(pending, name, md, signers=(self.keys.online["bins"],))
        self._write_snapshot_and_timestamp(conn, pending, now)
        self._store(conn, pending)
        return {role: v for role, (v, _b, _e) in pending.written.items()}

    def add_private_target(self, conn: Connection, role: str, path: str, target: TargetFile) -> dict[str, int]:
        """Add a private package's target to its own delegated role `role` (`p-<hex>`, signed by
        the bins key, served only to accounts that can see the package). The bin `path` hashes
        to gets a delegation of `<dir of path>/*` to `role` the first time; snapshot and timestamp
        name the role's version like any other (docs/format-decisions.md, "Private packages")."""
        self.check_marks(conn)
        bin_name = self.succinct(conn).get_role_for_target(path)
        pending = _Pending()
        now = _now()
        bins_signer = self.keys.online["bins"]
        bin_md = self._load(conn, bin_name, Targets)
        roles = dict(bin_md.signed.delegations.roles or {}) if bin_md.signed.delegations else {}
        if role not in roles:
            key = bins_signer.public_key
            roles[role] = DelegatedRole(role, [key.keyid], 1, True, paths=[path.rsplit("/", 1)[0] + "/*"])
            bin_md.signed.delegations = Delegations(keys={key.keyid: key}, roles=roles)
            self._bump(bin_md, now, bin_name)
            self._put(pending, bin_name, bin_md, signers=(bins_signer,))
        latest = self.latest(conn, role)
        if latest is not None:
            md: Metadata[Targets] = Metadata.from_bytes(latest[1])
            self._bump(md, now, role)
        else:
            md = Metadata(Targets(version=1, expires=now + dt.timedelta(seconds=self.expiry.of(role))))
        md.signed.targets[path] = target
        self._put(pending, role, md, signers=(bins_signer,))
        self._write_snapshot_and_timestamp(conn, pending, now)
        self._store(conn, pending)
        return {r: v for r, (v, _b, _e) in pending.written.items()}

    def refresh(self, conn: Connection) -> dict[str, int]:
        """Re-sign every online role with less than half its lifetime left; returns what was written."""
        self.check_marks(conn)
        now = _now()
        pending = _Pending()
        t = db.tuf_metadata
        newest = (sa.select(t.c.role, sa.func.max(t.c.version).label("v")).group_by(t.c.role)).subquery()
        rows = conn.execute(sa.select(t.c.role, t.c.expires).join(
            newest, sa.and_(t.c.role == newest.c.role, t.c.version == newest.c.v))).all()
        due = {r.role for r in rows if r.role != Root.type and self._due(r.role, r.expires, now)}
        for name in sorted(due - {Snapshot.type, Timestamp.type}):
            md = self._load(conn, name, Targets)
            self._bump(md, now, name)
            self._put(pending, name, md, signers=(self.keys.online["bins" if name != Targets.type else "targets"],))
        if pending.written or due & {Snapshot.type, Timestamp.type}:
            self._write_snapshot_and_timestamp(conn, pending, now, snapshot=bool(pending.written)
                                               or Snapshot.type in due)
            self._store(conn, pending)
        return {role: v for role, (v, _b, _e) in pending.written.items()}

    def _due(self, role: str, expires: str, now: dt.datetime) -> bool:
        left = dt.datetime.fromisoformat(expires.replace("Z", "+00:00")) - now
        return left.total_seconds() < self.expiry.of(role) / 2

    def _write_snapshot_and_timestamp(self, conn: Connection, pending: _Pending, now: dt.datetime, *,
                                      snapshot: bool = True) -> None:
        if snapshot:
            snap = self._load(conn, Snapshot.type, Snapshot)
            for name, (version, _data, _exp) in pending.written.items():
                snap.signed.meta[f"{name}.json"] = MetaFile(version)
            self._bump(snap, now, Snapshot.type)
            snap_bytes = self._put(pending, Snapshot.type, snap, signers=(self.keys.online["snapshot"],))
            snap_version = snap.signed.version
        else:
            latest = self.latest(conn, Snapshot.type)
            assert latest is not None
            snap_version, snap_bytes = latest
        ts = self._load(conn, Timestamp.type, Timestamp)
        ts.signed.snapshot_meta = self._snapshot_meta(snap_version, snap_bytes)
        self._bump(ts, now, Timestamp.type)
        self._put(pending, Timestamp.type, ts, signers=(self.keys.online["timestamp"],))

    @staticmethod
    def _snapshot_meta(version: int, data: bytes) -> MetaFile:
        import hashlib

        return MetaFile(version, length=len(data), hashes={"sha256": hashlib.sha256(data).hexdigest()})

    def _bump(self, md: Metadata[Any], now: dt.datetime, role: str) -> None:
        md.signed.version += 1
        md.signed.expires = now + dt.timedelta(seconds=self.expiry.of(role))

    def _load(self, conn: Connection, role: str, kind: type[Any]) -> Metadata[Any]:
        latest = self.latest(conn, role)
        if latest is None:
            raise RegistryError("METADATA_ROLLBACK", f"the repository has no {role} metadata", role=role)
        md: Metadata[Any] = Metadata.from_bytes(latest[1])
        if not isinstance(md.signed, kind):
            raise TypeError(f"{role} is not {kind.__name__} metadata")
        return md

    @staticmethod
    def _put(pending: _Pending, role: str, md: Metadata[Any], *, signers: Iterable[Signer]) -> bytes:
        md.signatures.clear() if signers else None
        for signer in signers:
            md.sign(signer, append=True)
        data = md.to_bytes(_SERIALIZER)
        pending.written[role] = (md.signed.version, data, md.signed.expires)
        return data

    def _store(self, conn: Connection, pending: _Pending) -> None:
        created = db.utcnow()
        conn.execute(sa.insert(db.tuf_metadata), [
            {"role": role, "version": v, "data": data, "expires": exp.strftime("%Y-%m-%dT%H:%M:%SZ"),
             "created_at": created}
            for role, (v, data, exp) in pending.written.items()])
        m = db.tuf_marks
        existing = {r.role: int(r.version) for r in conn.execute(
            sa.select(m.c.role, m.c.version).where(m.c.role.in_(list(pending.written))))}
        for role, (v, _d, _e) in pending.written.items():
            if role in existing:
                conn.execute(sa.update(m).where(m.c.role == role).values(version=v))
            else:
                conn.execute(sa.insert(m).values(role=role, version=v))

    # --- high-water marks (SECURITY.md 10 E9) --------------------------------------------------

    def _file_marks(self) -> dict[str, int]:
        try:
            data = json.loads(self.marks_file.read_bytes())
        except FileNotFoundError:
            return {}
        return {str(k): int(v) for k, v in data.items()}

    def check_marks(self, conn: Connection) -> None:
        # The node file is read before the database: it is written after each commit, so a
        # snapshot taken after reading it is at least as new (read after, a concurrent commit
        # could put the file ahead of this transaction's older snapshot: a false rollback).
        file_marks = self._file_marks()
        m, t = db.tuf_marks, db.tuf_metadata
        marks = {r.role: int(r.version) for r in conn.execute(sa.select(m.c.role, m.c.version))}
        for role, v in file_marks.items():
            marks[role] = max(v, marks.get(role, 0))
        newest = {r.role: int(r.v) for r in conn.execute(
            sa.select(t.c.role, sa.func.max(t.c.version).label("v")).group_by(t.c.role))}
        for role in (Timestamp.type, Snapshot.type, Targets.type):
            have, mark = newest.get(role, 0), marks.get(role, 0)
            if have < mark:
                raise RegistryError(
                    "METADATA_ROLLBACK", f"the repository's {role} metadata is at version {have}, below its "
                    f"high-water mark {mark}: this looks like a restored old backup; refusing to publish "
                    "metadata that goes backwards (docs/registry.md, Operations)", role=role, version=have, mark=mark)

    def after_commit(self, written: dict[str, int]) -> None:
        """Raise this node's file marks to what a committed update wrote (its return value)."""
        if not written:
            return
        with self._marks_lock:
            marks = self._file_marks()
            for role in (Timestamp.type, Snapshot.type, Targets.type):
                if role in written:
                    marks[role] = max(marks.get(role, 0), written[role])
            try:
                write_durable(self.marks_file, json.dumps(marks, sort_keys=True).encode())
            except OSError as e:  # the database's marks still hold; this copy catches up next time
                logger.error("could not write %s: %s", self.marks_file, e)
