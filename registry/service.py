"""The registry's operations, independent of HTTP: the FastAPI app (`registry.app`) and the CLI
(`registry.cli`) both call these.

Publish, the order that makes a version visible only when everything is durable (docs/registry.md,
"Durability order"):
1. the upload's bytes are complete and their SHA-256 (computed on receipt) is the digest the
   client names;
2. a cheap pre-check: an existing version with the same upload digest is returned unchanged
   (identical re-upload), any other existing version is `VERSION_EXISTS`;
3. `package_checks.check_and_countersign` (validation, signatures, name binding, countersignature);
4. the stored package goes into the blob store under its own SHA-256 (fsync, rename, fsync dir);
5. one database transaction: the repository lock, the version check again (a concurrent publish of
   the same version may have won: then 409, or success if its bytes were ours), the package and
   version rows, and the TUF bins, snapshot and timestamp naming the new target. Commit.
A crash before 5 commits leaves at most an orphan blob (never served, collected by gc) and the
upload, which can be finalised again.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import secrets
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection
from tuf.api.metadata import TargetFile

from arfsec import ArfError, Package
from arfsec.security import PublicKey, load_public_key
from registry import access as acc
from registry import audit, db
from registry.accounts import Principal, authenticate, token_hash
from registry.blobs import BlobStore, open_blob_store
from registry.errors import RegistryError
from registry.keys import RepoKeys, generate_keys
from registry.names import check_name, check_part
from registry.package_checks import check_and_countersign
from registry.settings import Settings
from registry.sharing import Sharing, check_visibility_change
from registry.tufrepo import DEFAULT_BIN_BITS, PRIVATE_PREFIX, TufRepository, target_path
from registry.uploads import Staged, Staging

__all__ = ["Principal", "Registry", "corrupt_blob", "init_registry"]

logger = logging.getLogger("registry")

ADMIN_SCOPES = ("admin", "publish", "pull")
_CRASH_AT = frozenset(filter(None, os.environ.get("ARFSEC_REGISTRY_CRASH_AT", "").split(",")))


# built once: every download and entry read runs them (registry.access holds the others)
_VERSION_ROW = sa.select(db.versions, db.packages.c.owner, db.packages.c.name.label("package_name"),
                         db.corrupt_blobs.c.detail.label("corrupt")).join(
    db.packages, db.packages.c.id == db.versions.c.package_id).outerjoin(
    db.corrupt_blobs, db.corrupt_blobs.c.sha256 == db.versions.c.sha256).where(
    db.packages.c.owner == sa.bindparam("owner"), db.packages.c.name == sa.bindparam("name"),
    db.versions.c.version == sa.bindparam("version"))


def corrupt_blob(sha: str) -> RegistryError:
    """The answer for a blob found corrupt (by size, by sha256 while served, or by gc --scrub)."""
    return RegistryError("BLOB_CORRUPT", "the stored package failed its integrity check and is not served "
                         "(an operator must restore it)", sha256=sha)


def crash_point(name: str) -> None:
    """Fault injection for the durability tests (SECURITY.md 10 E1-E3): with
    `ARFSEC_REGISTRY_CRASH_AT=name` in the server's environment, the process kills itself with
    SIGKILL here, as `kill -9` would. Unset (always, outside those tests) it does nothing."""
    if name in _CRASH_AT:
        logger.error("crash point %s: killing the server (ARFSEC_REGISTRY_CRASH_AT)", name)
        os.kill(os.getpid(), signal.SIGKILL)


def _token_hash(token: str) -> str:
    return token_hash(token)


def init_registry(settings: Settings, *, admin: str = "admin", root_keys: int = 1, root_threshold: int = 1,
                  root_out: Path | None = None, bit_length: int = DEFAULT_BIN_BITS) -> tuple[str, Path]:
    """Create a repository in `settings.data_dir`: keys, schema, TUF metadata version 1, the
    admin account and its first token. Returns (token, path of the initial root metadata)."""
    check_part(admin, "admin")
    if not 1 <= root_threshold <= root_keys:
        raise ValueError("--root-threshold must be between 1 and --root-keys")
    if not 1 <= bit_length <= 16:
        raise ValueError("--bin-bits must be between 1 and 16")
    data = settings.data_dir
    data.mkdir(parents=True, exist_ok=True)
    if settings.keys_dir.exists():
        raise FileExistsError(f"{data} already holds a registry (its keys/ exists)")
    keys = generate_keys(settings.keys_dir, root_keys=root_keys, root_out=root_out)
    database = db.Database(settings.effective_database_url)
    try:
        db.migrate(database)
        repo = TufRepository(keys, settings.marks_file, settings.expiry)
        token = "arfreg_" + secrets.token_urlsafe(32)
        with database.write() as conn:
            db.lock_repository(conn)
            if repo.latest(conn, "root") is not None:
                raise FileExistsError("the database already holds a registry's metadata")
            now = db.utcnow()
            account_id = conn.execute(sa.insert(db.accounts).values(name=admin, admin=True, created_at=now)
                                      .returning(db.accounts.c.id)).scalar_one()
            conn.execute(sa.insert(db.tokens).values(account_id=account_id, token_sha256=_token_hash(token),
                                                     scopes=" ".join(ADMIN_SCOPES), created_at=now, revoked=False))
            repo.initialise(conn, bit_length=bit_length, root_threshold=root_threshold)
            root = repo.latest(conn, "root")
            assert root is not None
        repo.after_commit({"root": 1, "targets": 1, "snapshot": 1, "timestamp": 1})
    finally:
        database.dispose()
    root_path = data / "root.json"
    from registry._fs import write_durable

    write_durable(root_path, root[1])
    return token, root_path


class Registry:
    """One server process's view of a registry (database, blobs, staging, TUF keys)."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.limits = settings.limits
        self.keys = RepoKeys.load(settings.keys_dir)
        self.keys.ensure_keyrelease(settings.keys_dir)
        self.db = db.Database(settings.effective_database_url)
        db.migrate(self.db)
        self.blobs: BlobStore = open_blob_store(settings.blobs_url, settings.data_dir)
        cleaned = self.blobs.clean_temp()
        if cleaned:
            logger.warning("removed %d temporary blob files left by a crash", cleaned)
        self.staging = Staging(settings.staging_dir, self.limits.max_entries)
        self.tuf = TufRepository(self.keys, settings.marks_file, settings.expiry)
        self._stop = threading.Event()
        self._refresher: threading.Thread | None = None
        # blobs whose bytes were hashed and matched since this process started (see download)
        self._verified: dict[str, tuple[int, float]] = {}
        self.sharing = Sharing(self.db)
        from arfsec.policy import default_policy, load_policy

        self.policy = load_policy(settings.policy_file) if settings.policy_file else default_policy()
        self.publish_keyrelease()

    def publish_keyrelease(self) -> dict[str, int]:
        """Put the key-release public key and its endpoint in the signed index (target
        `_registry/keyrelease.pem`, custom field `arfsec.keyRelease`; decision A7), so
        `arf protect --registry` takes it through TUF from the root it logged in with, never
        from an unsigned API answer. Runs at every start: a replaced `keys/keyrelease.pem`
        (rotation) is published as a new target version; an unchanged one writes nothing.
        Under the repository lock, so two processes starting together write it once."""
        from registry.keyrelease import ENDPOINT
        from registry.tufrepo import KEYRELEASE_TARGET

        public = self.keys.ensure_keyrelease(self.settings.keys_dir).public_key
        pem = public.to_pem()
        custom = {"arfsec": {"keyRelease": {"keyid": public.keyid, "type": public.type, "endpoint": ENDPOINT,
                                            "publicKeyPem": pem.decode("ascii")}}}
        target = TargetFile(len(pem), {"sha256": hashlib.sha256(pem).hexdigest()}, KEYRELEASE_TARGET,
                            unrecognized_fields={"custom": custom})
        written: dict[str, int] = {}
        try:
            with self.db.read() as conn:
                if self.tuf.find_target(conn, KEYRELEASE_TARGET) == target:
                    return written
            with self.db.write() as conn:
                db.lock_repository(conn)
                if self.tuf.find_target(conn, KEYRELEASE_TARGET) != target:
                    written = self.tuf.add_targets(conn, [(KEYRELEASE_TARGET, target)])
        except RegistryError as e:  # METADATA_ROLLBACK: serve, but clients refuse to protect to it
            logger.error("the key-release key is not in the signed index: %s", e.message)
            return written
        self.tuf.after_commit(written)
        if written:
            logger.info("published the key-release key %s in the signed index", public.keyid)
        return written

    def close(self) -> None:
        self._stop.set()
        if self._refresher is not None:
            self._refresher.join(timeout=5)
        self.db.dispose()

    # --- refresh job ---------------------------------------------------------------------

    def start_refresh_job(self) -> None:
        def loop() -> None:
            while not self._stop.wait(self.settings.refresh_interval):
                try:
                    self.refresh_metadata()
                except Exception:  # the job must keep running; the next round retries
                    logger.exception("TUF metadata refresh failed")

        self._refresher = threading.Thread(target=loop, name="tuf-refresh", daemon=True)
        self._refresher.start()

    def refresh_metadata(self) -> dict[str, int]:
        with self.db.write() as conn:
            db.lock_repository(conn)
            written = self.tuf.refresh(conn)
        self.tuf.after_commit(written)
        if written:
            logger.info("re-signed %s", ", ".join(sorted(written)))
        return written

    # --- identity --------------------------------------------------------------------------

    def authenticate(self, token: str | None) -> Principal:
        with self.db.read() as conn:
            return authenticate(conn, token)

    def require(self, principal: Principal, scope: str, owner: str | None = None, name: str | None = None) -> None:
        """`publish` on `owner/name`: the token's scope covers it and the account owns the
        namespace (or maintains the package, or is an administrator); `admin`: the admin scope."""
        if scope == "admin":
            if not principal.has_admin:
                self._denied(principal, "the token lacks the 'admin' scope", scope="admin")
            return
        if scope != "publish":
            raise ValueError(scope)
        target = owner if owner is not None else principal.user
        if not principal.scope_covers(target, name):
            self._denied(principal, f"the token's scopes do not cover publishing to {target}/{name or '*'}",
                         scope="publish", owner=target, package=f"{target}/{name}" if name else None)
        if owner is None or owner == principal.user or principal.admin:
            return
        with self.db.read() as conn:
            access = acc.load_access(conn, owner, name) if name is not None else None
        if access is None or principal.user not in access.maintainers:
            self._denied(principal, f"{principal.user} may not publish under {owner}/", owner=owner,
                         package=f"{owner}/{name}" if name else None)

    def _denied(self, principal: Principal, message: str, **detail: Any) -> None:
        audit.append_alone(self.db, "access.denied", actor=principal.user, package=detail.get("package"),
                           reason=message, tokenId=principal.token_id)
        raise RegistryError("DENIED", message, **detail)

    # --- signing keys ----------------------------------------------------------------------

    def register_key(self, principal: Principal, label: str, pem: str) -> dict[str, Any]:
        self.require(principal, "publish")  # a token that may publish to the account's own namespace
        check_part(label, "name")
        try:
            key = load_public_key(pem.encode("utf-8"), limits=self.limits)
        except ArfError as e:
            raise RegistryError("MANIFEST_INVALID", f"not a public key: {e.message}", field="publicKeyPem") from None
        if not key.can_sign and key.type != "x25519":
            raise RegistryError("MANIFEST_INVALID", f"a {key.type} key can neither sign packages nor receive "
                                "content keys", field="publicKeyPem")
        k = db.signing_keys
        with self.db.write() as conn:
            row = conn.execute(sa.select(k.c.account_id).where(k.c.keyid == key.keyid)).first()
            if row is not None and int(row.account_id) != principal.account_id:
                raise RegistryError("DENIED", "this key is registered to another account", keyid=key.keyid)
            if row is None:
                conn.execute(sa.insert(k).values(keyid=key.keyid, account_id=principal.account_id, name=label,
                                                 public_key_pem=key.to_pem().decode("ascii"), revoked=False,
                                                 created_at=db.utcnow()))
                audit.append(conn, "key.register", actor=principal.user, keyid=key.keyid, name=label)
        return {"keyid": key.keyid, "user": principal.user, "name": label}

    def revoke_key(self, principal: Principal, keyid: str) -> dict[str, Any]:
        """Revoke a registered key: from now on publish refuses it, and pulls stop trusting
        versions it alone signed (rotation: register the new key first)."""
        k, a = db.signing_keys, db.accounts
        with self.db.write() as conn:
            row = conn.execute(sa.select(k.c.account_id, k.c.revoked, a.c.name).join(a, a.c.id == k.c.account_id)
                               .where(k.c.keyid == keyid)).first() if _printable(keyid) else None
            if row is None or (int(row.account_id) != principal.account_id and not principal.has_admin):
                raise RegistryError("NAME_UNKNOWN", "no such key", keyid=_shown_id(keyid))
            if not row.revoked:
                conn.execute(sa.update(k).where(k.c.keyid == keyid).values(revoked=True))
                audit.append(conn, "key.revoke", actor=principal.user, keyid=keyid, user=row.name)
        return self.get_key(keyid)

    def list_keys(self, user: str | None) -> list[dict[str, Any]]:
        if user is not None:
            check_part(user, "user")  # account names are names: nothing else (a NUL included) reaches SQL
        k, a = db.signing_keys, db.accounts
        q = sa.select(k, a.c.name.label("user")).join(a, a.c.id == k.c.account_id).order_by(k.c.created_at)
        if user is not None:
            q = q.where(a.c.name == user)
        with self.db.read() as conn:
            return [_key_row(r) for r in conn.execute(q)]

    def get_key(self, keyid: str) -> dict[str, Any]:
        if not _printable(keyid):  # no key id holds a control character; PostgreSQL refuses a NUL
            raise RegistryError("NAME_UNKNOWN", "no such key", keyid=_shown_id(keyid))
        k, a = db.signing_keys, db.accounts
        with self.db.read() as conn:
            row = conn.execute(sa.select(k, a.c.name.label("user")).join(a, a.c.id == k.c.account_id)
                               .where(k.c.keyid == keyid)).first()
        if row is None:
            raise RegistryError("NAME_UNKNOWN", "no such key", keyid=keyid[:64])
        return _key_row(row)

    def _account_keys(self, conn: Connection, account_id: int) -> dict[str, PublicKey]:
        k = db.signing_keys
        rows = conn.execute(sa.select(k.c.keyid, k.c.public_key_pem)
                            .where(k.c.account_id == account_id, k.c.revoked.is_(False)))
        keys = {r.keyid: load_public_key(r.public_key_pem.encode("ascii")) for r in rows}
        # X25519 keys receive released content keys (registry.keyrelease); only signing keys sign
        return {keyid: key for keyid, key in keys.items() if key.can_sign}

    def _known_keys(self, conn: Connection, keyids: list[str]) -> dict[str, tuple[str, bool]]:
        k, a = db.signing_keys, db.accounts
        rows = conn.execute(sa.select(k.c.keyid, k.c.revoked, a.c.name).join(a, a.c.id == k.c.account_id))
        return {r.keyid: (str(r.name), bool(r.revoked)) for r in rows}

    # --- uploads ---------------------------------------------------------------------------

    def start_upload(self, principal: Principal, full_name: str, version: str, size: int) -> dict[str, Any]:
        from registry.names import check_version, split_name

        owner, name = split_name(full_name)
        check_version(version)
        self.require(principal, "publish", owner, name)
        limit = self.limits.registry_max_package_bytes
        if size < 1 or size > limit:
            raise RegistryError("SIZE_INVALID", f"a package must be 1 to {limit} bytes (registry_max_package_bytes)",
                                limit="registry_max_package_bytes", maximum=limit, size=size)
        with self.db.write() as conn:
            used = self._owner_bytes(conn, owner)
            owner_limit = self.limits.registry_max_owner_bytes
            if used + size > owner_limit:
                raise RegistryError("SIZE_INVALID", f"{owner}/ would hold {used + size} bytes, over its "
                                    f"{owner_limit} (registry_max_owner_bytes)", limit="registry_max_owner_bytes",
                                    maximum=owner_limit, used=used, size=size)
            upload_id = secrets.token_hex(16)
            self.staging.create(upload_id)
            conn.execute(sa.insert(db.uploads).values(id=upload_id, account_id=principal.account_id, owner=owner,
                                                      name=name, version=version, size=size,
                                                      created_at=db.utcnow()))
        return {"uploadId": upload_id, "location": f"/api/v1/uploads/{upload_id}", "offset": 0}

    @staticmethod
    def _owner_bytes(conn: Connection, owner: str) -> int:
        p, v = db.packages, db.versions
        return int(conn.execute(sa.select(sa.func.coalesce(sa.func.sum(v.c.size), 0))
                                .join(p, p.c.id == v.c.package_id).where(p.c.owner == owner)).scalar_one())

    def upload_row(self, principal: Principal, upload_id: str) -> Any:
        u = db.uploads
        if len(upload_id) != 32 or not all(c in "0123456789abcdef" for c in upload_id):
            raise RegistryError("BLOB_UPLOAD_UNKNOWN", "no such upload", upload=upload_id[:64])
        with self.db.read() as conn:
            row = conn.execute(sa.select(u).where(u.c.id == upload_id)).first()
        if row is None or int(row.account_id) != principal.account_id or not self.staging.path(upload_id).exists():
            raise RegistryError("BLOB_UPLOAD_UNKNOWN", "no such upload (finished, cancelled or expired)",
                                upload=upload_id)
        return row

    def upload_status(self, principal: Principal, upload_id: str) -> dict[str, int]:
        row = self.upload_row(principal, upload_id)
        with self.staging.opened(upload_id) as staged:
            return {"offset": staged.offset, "size": int(row.size)}

    def cancel_upload(self, principal: Principal, upload_id: str) -> None:
        self.upload_row(principal, upload_id)
        with self.staging.opened(upload_id):
            self._drop_upload(upload_id)

    def _drop_upload(self, upload_id: str) -> None:
        with self.db.write() as conn:
            conn.execute(sa.delete(db.uploads).where(db.uploads.c.id == upload_id))
        self.staging.remove(upload_id)

    # --- publish ---------------------------------------------------------------------------

    def finalize(self, principal: Principal, upload_id: str, digest: str | None,
                 visibility: str | None = None) -> dict[str, Any]:
        row = self.upload_row(principal, upload_id)
        if visibility is not None and visibility not in acc.VISIBILITIES:
            raise RegistryError("MANIFEST_INVALID", "visibility is public, private or gated", field="visibility")
        if digest is None or not digest.startswith("sha256:") or len(digest) != 71 or \
                not all(c in "0123456789abcdef" for c in digest[7:]):
            raise RegistryError("DIGEST_INVALID", "finalising needs ?digest=sha256:<64 lower-case hex digits>",
                                field="digest")
        owner, name, version, size = str(row.owner), str(row.name), str(row.version), int(row.size)
        with self.staging.opened(upload_id) as staged:
            if staged.offset != size:
                raise RegistryError("BLOB_UPLOAD_INVALID", f"the upload holds {staged.offset} of its {size} bytes",
                                    offset=staged.offset, size=size)
            if not staged.matches(digest[7:]):
                raise RegistryError("DIGEST_INVALID", "the uploaded bytes do not have this digest",
                                    digest=digest, size=size)
            upload_sha = digest[7:]
            existing = self._existing(owner, name, version, upload_sha)
            if existing is not None:
                self._drop_upload(upload_id)
                return existing
            try:
                return self._publish(principal, staged, owner, name, version, upload_sha, size, visibility)
            finally:
                # refused or done: the staging file was checked (and perhaps countersigned); a
                # retry starts a new upload
                self._drop_upload(upload_id)

    def _existing(self, owner: str, name: str, version: str, upload_sha: str) -> dict[str, Any] | None:
        with self.db.read() as conn:
            row = self._version_row(conn, owner, name, version)
        if row is None:
            return None
        if upload_sha in (row.upload_sha256, row.sha256):
            return self._version_object(row)
        raise RegistryError("VERSION_EXISTS", f"{owner}/{name}@{version} is published with other bytes; "
                            "versions are immutable", name=f"{owner}/{name}", version=version)

    def _publish(self, principal: Principal, staged: Staged, owner: str, name: str, version: str,
                 upload_sha: str, upload_size: int, visibility: str | None = None) -> dict[str, Any]:
        full = f"{owner}/{name}"
        with self.db.read() as conn:
            current = acc.load_access(conn, owner, name)
        private = (visibility or (current.visibility if current else "public")) == "private"
        if visibility is not None and current is not None:
            with self.db.read() as conn:  # refuse before storing anything (registry.sharing says why)
                check_visibility_change(conn, principal, current, visibility)
        with self.db.read() as conn:
            # a repository behind its high-water marks refuses before anything is stored (E9)
            self.tuf.check_marks(conn)
            registered = self._account_keys(conn, principal.account_id)
            known = self._known_keys(conn, list(registered))
        facts = check_and_countersign(staged.path, name=full, version=version, registered=registered,
                                      known_keys=known, countersign=self.keys.countersign, limits=self.limits,
                                      received=staged.scanner.digests())
        if facts.in_place:
            sha, size = staged.sha256_after_tail_rewrite(facts.envelope_offset)
        else:
            sha, size = _sha256_file(staged.path)
        self.blobs.put_file(staged.path, sha, size)
        crash_point("after-blob")
        role = (current.private_role if current is not None else None) or PRIVATE_PREFIX + secrets.token_hex(16)
        path = f"_p/{role}/{version}.arf" if private else target_path(owner, name, version)
        info = {"signers": facts.signers, "metadata": facts.metadata, "lods": facts.lods,
                "protected": facts.protected, "envelopeSha256": facts.envelope_sha256, "document": facts.document}
        target = TargetFile(size, {"sha256": sha}, path,
                            unrecognized_fields={"custom": facts.custom(full, version, self.keys.countersign.keyid)})
        try:
            written = self._commit(principal, owner, name, version, sha, size, upload_sha, upload_size, path, info,
                                   facts.description, target, visibility, role if private else None)
        except BaseException:
            self._forget_blob(sha)
            raise
        if written is not None:
            self.tuf.after_commit(written)
            crash_point("after-commit")
            logger.info("published %s@%s sha256:%s (%d bytes) by %s", full, version, sha, size, principal.user)
        else:
            self._forget_blob(sha)
        with self.db.read() as conn:
            row = self._version_row(conn, owner, name, version)
        return self._version_object(row)

    def _commit(self, principal: Principal, owner: str, name: str, version: str, sha: str, size: int,
                upload_sha: str, upload_size: int, path: str, info: dict[str, Any], description: str | None,
                target: TargetFile, visibility: str | None, private_role: str | None) -> dict[str, int] | None:
        """Step 5 of the module docstring; None when an identical concurrent publish won."""
        full = f"{owner}/{name}"
        now = db.utcnow()
        with self.db.write() as conn:
            db.lock_repository(conn)
            row = self._version_row(conn, owner, name, version)
            if row is not None:  # a concurrent publish of this version committed first
                if upload_sha in (row.upload_sha256, row.sha256):
                    return None
                raise RegistryError("VERSION_EXISTS", f"{full}@{version} is published with other bytes; versions "
                                    "are immutable", name=full, version=version)
            p = db.packages
            pkg = conn.execute(sa.select(p.c.id).where(p.c.owner == owner, p.c.name == name)).first()
            if pkg is None:
                package_id = conn.execute(sa.insert(p).values(
                    owner=owner, name=name, description=description, created_at=now,
                    visibility=visibility or "public", private_role=private_role).returning(p.c.id)).scalar_one()
            else:
                package_id = int(pkg.id)
                conn.execute(sa.update(p).where(p.c.id == package_id).values(description=description))
                current = acc.load_access(conn, owner, name)
                assert current is not None
                if visibility is not None:
                    self.sharing.set_visibility(conn, principal, current, visibility)
                elif (current.visibility == "private") != (private_role is not None):
                    raise RegistryError("VERSION_EXISTS", f"the visibility of {full} changed during this publish; "
                                        "publish again", name=full)
            conn.execute(sa.insert(db.versions).values(
                package_id=package_id, version=version, sha256=sha, size=size, upload_sha256=upload_sha,
                upload_size=upload_size, published_at=now, yanked=False, yank_reason=None, target_path=path,
                info=json.dumps(info, sort_keys=True)))
            if private_role is not None:
                written = self.tuf.add_private_target(conn, private_role, path, target)
            else:
                written = self.tuf.add_targets(conn, [(path, target)])
            audit.append(conn, "publish", actor=principal.user, package=full, version=version, digest=sha,
                         size=size, visibility=visibility or ("private" if private_role else None))
            crash_point("in-commit")
        return written

    def _forget_blob(self, sha: str) -> None:
        """Remove a blob this publish stored when no version names it (it lost, or failed to commit)."""
        try:
            with self.db.read() as conn:
                used = conn.execute(sa.select(db.versions.c.id).where(db.versions.c.sha256 == sha).limit(1)).first()
            if used is None:
                self.blobs.delete(sha)
        except Exception:  # gc collects it later
            logger.warning("could not remove unreferenced blob %s; gc will", sha, exc_info=True)

    # --- reads -----------------------------------------------------------------------------

    @staticmethod
    def _version_row(conn: Connection, owner: str, name: str, version: str) -> Any:
        return conn.execute(_VERSION_ROW, {"owner": owner, "name": name, "version": version}).first()

    @staticmethod
    def _version_object(row: Any) -> dict[str, Any]:
        info = json.loads(row.info)
        return {"name": f"{row.owner}/{row.package_name}", "version": row.version, "sha256": row.sha256,
                "size": int(row.size), "uploadSha256": row.upload_sha256, "publishedAt": row.published_at,
                "yanked": bool(row.yanked), "yankReason": row.yank_reason, "targetPath": row.target_path,
                "signers": info["signers"], "metadata": info["metadata"], "lods": info["lods"],
                "protected": info["protected"]}

    def version(self, owner: str, name: str, version: str, who: Principal | None = None) -> dict[str, Any]:
        return self._version_object(self._readable_version(who, owner, name, version, "read-metadata", "version"))

    def _require_version(self, owner: str, name: str, version: str) -> Any:
        check_name(owner, name, version)
        with self.db.read() as conn:
            row = self._version_row(conn, owner, name, version)
        if row is None:
            raise RegistryError("NAME_UNKNOWN", f"{owner}/{name}@{version} is not published",
                                name=f"{owner}/{name}", version=version)
        return row

    def _readable_version(self, who: Principal | None, owner: str, name: str, version: str, action: str,
                          route: str) -> Any:
        """The version row, after visibility and the policy (registry.access, steps 1-4)."""
        check_name(owner, name, version)
        with self.db.read() as conn:
            access = acc.load_access(conn, owner, name)
            row = self._version_row(conn, owner, name, version) if access is not None else None
            visible = access is not None and access.can_see(who)
            if row is not None and visible:
                assert access is not None
                acc.decide_read(self.db, self.policy, conn, who, access, row, action)
        if row is None or not visible:
            if access is not None and not visible:
                acc.audit_hidden(self.db, who, f"{owner}/{name}", version, route)
            raise acc.hidden(f"{owner}/{name}@{version}", name=f"{owner}/{name}", version=version)
        return row

    def package(self, owner: str, name: str, who: Principal | None = None) -> dict[str, Any]:
        check_name(owner, name)
        p, v = db.packages, db.versions
        with self.db.read() as conn:
            access = acc.load_access(conn, owner, name)
            visible = access is not None and access.can_see(who)
            rows = conn.execute(sa.select(v, p.c.owner, p.c.name.label("package_name"))
                                .join(p, p.c.id == v.c.package_id)
                                .where(p.c.owner == owner, p.c.name == name).order_by(v.c.id)).all() if visible else []
            if rows:
                assert access is not None
                acc.decide_read(self.db, self.policy, conn, who, access, rows[-1], "read-metadata")
        if not rows:
            if access is not None and not visible:
                acc.audit_hidden(self.db, who, f"{owner}/{name}", None, "package")
            raise acc.hidden(f"{owner}/{name}", name=f"{owner}/{name}")
        assert access is not None
        return {"name": f"{owner}/{name}", "owner": owner, "visibility": access.visibility,
                "versions": [self._version_object(r) for r in rows]}

    def search(self, query: str, who: Principal | None = None) -> list[dict[str, Any]]:
        if len(query) > self.limits.registry_max_query:
            raise RegistryError("NAME_INVALID", f"a query is at most {self.limits.registry_max_query} characters",
                                field="q", limit="registry_max_query")
        if not _printable(query):
            raise RegistryError("NAME_INVALID", "a query holds no control characters", field="q")
        p, v = db.packages, db.versions
        like = "%" + query.lower().replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_") + "%"
        full = p.c.owner + "/" + p.c.name
        with self.db.read() as conn:
            pkgs = conn.execute(sa.select(p.c.id, p.c.owner, p.c.name, p.c.description, p.c.visibility)
                                .where(sa.or_(sa.func.lower(full).like(like, escape="\\"),
                                              sa.func.lower(sa.func.coalesce(p.c.description, "")).like(
                                                  like, escape="\\")), acc.visible_clause(who))
                                .order_by(p.c.owner, p.c.name).limit(self.limits.registry_max_search_results)).all()
            out = []
            for pkg in pkgs:
                latest = conn.execute(sa.select(v.c.version).where(v.c.package_id == pkg.id, v.c.yanked.is_(False))
                                      .order_by(v.c.id.desc()).limit(1)).scalar()
                out.append({"name": f"{pkg.owner}/{pkg.name}", "latest": latest, "description": pkg.description,
                            "visibility": pkg.visibility})
        return out

    def yank(self, principal: Principal, owner: str, name: str, version: str, reason: str) -> dict[str, Any]:
        row = self._readable_version(principal, owner, name, version, "read-metadata", "yank")
        self.require(principal, "publish", owner, name)
        if len(reason) > 1000:
            raise RegistryError("MANIFEST_INVALID", "a yank reason is at most 1000 characters", field="reason")
        with self.db.write() as conn:
            conn.execute(sa.update(db.versions).where(db.versions.c.id == row.id)
                         .values(yanked=True, yank_reason=reason))
            audit.append(conn, "yank", actor=principal.user, package=f"{owner}/{name}", version=version,
                         digest=row.sha256, reason=reason)
        return self.version(owner, name, version, principal)

    # --- downloads -------------------------------------------------------------------------

    def blob_for(self, owner: str, name: str, version: str, who: Principal | None = None,
                 route: str = "download", action: str = "download") -> tuple[str, int]:
        """The version's sound blob for `who`, after visibility and the policy for `action`
        (`download`; the web pages read the stored document for `read-metadata`)."""
        row = self._readable_version(who, owner, name, version, action, route)
        sha, size = str(row.sha256), int(row.size)
        self._check_blob(sha, size, row.corrupt)
        return sha, size

    def blob_for_target(self, path: str, who: Principal | None = None) -> tuple[str, int]:
        """`DIR/<sha256>.BASE` (a consistent-snapshot target URL) -> its blob, after the same
        checks as a download: knowing a digest is not authorisation (SECURITY.md 10 D6)."""
        unknown = RegistryError("BLOB_UNKNOWN", "no such target", path=path[:200])
        dirname, sep, base = path.rpartition("/")
        sha, dot, rest = base.partition(".")
        if not sep or not dot or not rest.endswith(".arf") or len(path) > 400 or not _printable(path):
            raise unknown
        p, v = db.packages, db.versions
        with self.db.read() as conn:
            row = conn.execute(sa.select(p.c.owner, p.c.name, v.c.version).join(p, p.c.id == v.c.package_id)
                               .where(v.c.target_path == f"{dirname}/{rest}")).first()
        if row is None:
            raise unknown
        try:
            blob_sha, size = self.blob_for(str(row.owner), str(row.name), str(row.version), who, route="tuf-target")
        except RegistryError as e:
            if e.oci_code in ("BLOB_CORRUPT", "DENIED"):
                raise
            raise unknown from None
        if blob_sha != sha:
            raise unknown
        return blob_sha, size

    def _check_blob(self, sha: str, size: int, corrupt: str | None) -> None:
        """`corrupt`: the blob's `corrupt_blobs` entry, read with the version row."""
        if corrupt is not None:
            raise corrupt_blob(sha)
        actual = self.blobs.size(sha)
        if actual is None:
            raise RegistryError("BLOB_CORRUPT", "the stored package is missing from the blob store", sha256=sha)
        if actual != size:
            self.mark_corrupt(sha, f"size {actual}, recorded {size}")
            raise corrupt_blob(sha)

    def mark_corrupt(self, sha: str, detail: str) -> None:
        logger.error("ALERT: blob sha256:%s is corrupt (%s); it will not be served", sha, detail)
        with self.db.write() as conn:
            exists = conn.execute(sa.select(db.corrupt_blobs.c.sha256).where(db.corrupt_blobs.c.sha256 == sha)).first()
            if exists is None:
                conn.execute(sa.insert(db.corrupt_blobs).values(sha256=sha, found_at=db.utcnow(), detail=detail))

    def needs_verification(self, sha: str) -> bool:
        """Whether a whole-body download must hash the blob as it streams: the first one per process
        does; later ones trust that first check (and `arf registry gc --scrub`)."""
        return sha not in self._verified

    def verified(self, sha: str, size: int) -> None:
        self._verified[sha] = (size, time.time())

    def entry(self, owner: str, name: str, version: str, entry: str,
              who: Principal | None = None) -> tuple[int, Iterator[bytes]]:
        sha, _size = self.blob_for(owner, name, version, who, route="entry")
        f = self.blobs.open(sha)
        try:
            pkg = Package.open(f, limits=self.limits)
        except ArfError as e:
            f.close()
            self.mark_corrupt(sha, f"unreadable: {e.message}")
            raise RegistryError("BLOB_CORRUPT", "the stored package cannot be read", sha256=sha) from None
        reader = pkg.reader
        if entry not in reader.names():
            pkg.close()
            f.close()
            raise RegistryError("NAME_UNKNOWN", "the package has no such entry", entry=entry[:200])
        length = reader.info(entry).size

        def body() -> Iterator[bytes]:
            try:
                yield from reader.iter_data(entry)
            finally:
                pkg.close()
                f.close()

        return length, body()

    # --- TUF -------------------------------------------------------------------------------

    def metadata_file(self, filename: str, who: Principal | None = None) -> bytes:
        role, version = _parse_metadata_name(filename)
        if role.startswith(PRIVATE_PREFIX):
            self._check_private_role(role, who, filename)
        with self.db.read() as conn:
            if version is None:
                latest = self.tuf.latest(conn, role)
                data = latest[1] if latest else None
            else:
                data = self.tuf.get(conn, role, version)
        if data is None:
            raise RegistryError("NAME_UNKNOWN", "no such metadata", file=filename[:100])
        return data

    def _check_private_role(self, role: str, who: Principal | None, filename: str) -> None:
        """A private package's TUF role is served to whoever can see the package (after the
        policy's read-metadata on its newest version), and is unknown to everyone else."""
        p, v = db.packages, db.versions
        with self.db.read() as conn:
            pkg = conn.execute(sa.select(p.c.owner, p.c.name).where(p.c.private_role == role)).first()
            access = acc.load_access(conn, str(pkg.owner), str(pkg.name)) if pkg is not None else None
            if access is not None and access.can_see(who):
                newest = conn.execute(sa.select(v).where(v.c.package_id == access.package_id)
                                      .order_by(v.c.id.desc()).limit(1)).first()
                if newest is not None:
                    acc.decide_read(self.db, self.policy, conn, who, access, newest, "read-metadata")
                return
        if access is not None:
            acc.audit_hidden(self.db, who, access.full, None, "tuf-metadata")
        raise RegistryError("NAME_UNKNOWN", "no such metadata", file=filename[:100])

    def _keyrelease_info(self) -> dict[str, Any]:
        from registry.keyrelease import ENDPOINT

        release = self.keys.ensure_keyrelease(self.settings.keys_dir).public_key
        # countersigned, so a client holding the countersign key from a pulled package's TUF
        # custom field (registryKeyid) can check it; `arf protect --registry` checks it that way
        signature = self.keys.countersign.sign(release.to_pem())
        import base64

        return {"keyid": release.keyid, "publicKeyPem": release.to_pem().decode("ascii"), "endpoint": ENDPOINT,
                "signature": base64.b64encode(signature).decode("ascii")}

    def registry_info(self) -> dict[str, Any]:
        key = self.keys.countersign.public_key
        return {"name": self.settings.name, "apiVersion": 1,
                "tuf": {"metadataUrl": "/tuf/metadata/", "targetsUrl": "/tuf/targets/"},
                "countersignKey": {"keyid": key.keyid, "publicKeyPem": key.to_pem().decode("ascii")},
                "keyRelease": self._keyrelease_info(),
                "limits": {"maxPackageBytes": self.limits.registry_max_package_bytes,
                           "maxOwnerBytes": self.limits.registry_max_owner_bytes,
                           "chunkBytes": self.limits.registry_chunk_bytes}}


def _parse_metadata_name(filename: str) -> tuple[str, int | None]:
    """`timestamp.json`, `root.json` (newest) or `V.ROLE.json`; anything else is unknown."""
    if not filename.endswith(".json") or len(filename) > 100:
        raise RegistryError("NAME_UNKNOWN", "no such metadata", file=filename[:100])
    stem = filename[:-5]
    if stem in ("timestamp", "root"):
        return stem, None
    version, _, role = stem.partition(".")
    if not version.isdigit() or not version.isascii() or not role or len(version) > 9 or \
            not all(c.isascii() and (c.isalnum() or c == "-") for c in role) or role == "timestamp":
        raise RegistryError("NAME_UNKNOWN", "no such metadata", file=filename[:100])
    return role, int(version)


def _sha256_file(path: Path) -> tuple[str, int]:
    h = hashlib.sha256()
    size = 0
    with open(path, "rb", buffering=0) as f:
        while data := f.read(1 << 20):
            h.update(data)
            size += len(data)
    return h.hexdigest(), size


def _key_row(r: Any) -> dict[str, Any]:
    return {"keyid": r.keyid, "name": r.name, "user": r.user, "publicKeyPem": r.public_key_pem,
            "revoked": bool(r.revoked)}


def _unauthorized(message: str) -> RegistryError:
    return RegistryError("UNAUTHORIZED", message, headers={"WWW-Authenticate": 'Bearer realm="arfsec"'})


def _printable(value: str) -> bool:
    """No C0/C1 control character (NUL included): such a string names nothing the registry holds."""
    return not any(ord(c) < 0x20 or 0x7F <= ord(c) < 0xA0 for c in value)


def _shown_id(value: str) -> str:
    return value[:64].encode("unicode_escape").decode("ascii")
