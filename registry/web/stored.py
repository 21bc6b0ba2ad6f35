"""What a package page shows that only the stored bytes can tell, read once per blob.

A published blob never changes (it is addressed by its sha256), so what it holds is read once
per server process and kept (bounded, least recently used first): the avatar's metadata (the
signed document's, not the registry's copy), each asset's LODs with their entries, bytes and
whether any item is protected, and the stored animation sequences with their time ranges
(glTF animation name, seconds), which the 3D preview plays.

The signature check is separate (`verification`): it depends on which keys are registered to
the owner *now*, so its cache key is the blob and that key set.

Checks, in order, for `verification`:
1. the blob is the version's (the service's `blob_for`: corrupt or missing blobs are refused);
2. `arfsec.security.check_package` on the stored bytes, trusting the unrevoked keys registered to
   the accounts that may publish under the owner (the owner's, and administrators', as
   `Registry.require` rules for publish): container, envelope, every signature, every entry's
   sha256;
3. the registry's countersignature is looked up among the verified signatures by the
   registry's own key id.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from arfsec import ArfError, Package
from arfsec.model import Metadata
from arfsec.security import TrustPolicy, check_package, load_public_key
from registry.errors import RegistryError
from registry.package_checks import lod_entries
from registry.service import Principal, Registry

__all__ = ["LodView", "SequenceView", "SignerView", "StoredView", "Verification", "stored_view", "verification"]

K = TypeVar("K")
V = TypeVar("V")


class _Cache(Generic[K, V]):
    """A small LRU map guarded by a lock; `get_or(key, make)` runs `make` outside the lock."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._items: OrderedDict[K, V] = OrderedDict()
        self._lock = threading.Lock()

    def get_or(self, key: K, make: Callable[[], V]) -> V:
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key]
        value = make()
        with self._lock:
            self._items[key] = value
            while len(self._items) > self.size:
                self._items.popitem(last=False)
        return value


@dataclass(frozen=True)
class LodView:
    asset: str
    lod: str
    entries: tuple[str, ...]
    bytes: int
    protected: bool
    protected_entries: tuple[str, ...]


@dataclass(frozen=True)
class SequenceView:
    name: str
    track: str
    animation: str  # the glTF animation the exported LOD carries for this track
    start: float  # seconds
    end: float


@dataclass(frozen=True)
class StoredView:
    metadata: Metadata
    lods: tuple[LodView, ...]
    sequences: tuple[SequenceView, ...]
    entry_sizes: dict[str, int] = field(default_factory=dict)

    def lod(self, asset: str, lod: str) -> LodView | None:
        return next((x for x in self.lods if x.asset == asset and x.lod == lod), None)


_views: _Cache[str, StoredView] = _Cache(64)


def stored_view(registry: Registry, owner: str, name: str, version: str, who: Principal | None) -> StoredView:
    """The stored package's document facts (cached per blob sha256), for a viewer who may read
    the version's metadata (checked here, before the cache, on every call)."""
    sha, _size = registry.blob_for(owner, name, version, who, route="page", action="read-metadata")
    return _views.get_or(sha, lambda: _read_view(registry, sha))


def open_stored(registry: Registry, sha: str) -> tuple[Any, Package]:
    """The blob's file and the package on it (the caller closes both)."""
    f = registry.blobs.open(sha)
    try:
        return f, Package.open(f, limits=registry.limits)
    except ArfError as e:
        f.close()
        registry.mark_corrupt(sha, f"unreadable: {e.message}")
        raise RegistryError("BLOB_CORRUPT", "the stored package cannot be read", sha256=sha) from None


def _read_view(registry: Registry, sha: str) -> StoredView:
    f, pkg = open_stored(registry, sha)
    try:
        return StoredView(pkg.document.metadata, tuple(_lods(pkg)), tuple(_sequences(pkg, registry)),
                          {e.name: e.size for e in pkg.reader.entries})
    finally:
        pkg.close()
        f.close()


def _lods(pkg: Package) -> list[LodView]:
    return [LodView(r.asset, r.lod, r.entries, r.bytes, bool(r.protected), r.protected) for r in lod_entries(pkg)]


def _sequences(pkg: Package, registry: Registry) -> list[SequenceView]:
    """Named sequences of the unprotected stored tracks, in seconds of their track's timescale."""
    from arfsec.stream import ConfigUnit, decode_stream
    from arfsec.tracks import read_index, stored_streams

    try:
        index = read_index(pkg, limits=registry.limits)
    except ArfError:
        return []  # a malformed index.json: nothing to play (validation reported it at publish)
    out = []
    for s in stored_streams(pkg):
        seqs = [q for q in index if q.uri == s.entry]
        if s.protected or not seqs:
            continue
        data = pkg.read_item(s.item) if s.item is not None else pkg.read_entry(s.entry)
        try:
            units = decode_stream(data, limits=registry.limits).units
        except ArfError:
            continue
        config = next((u for u in units if isinstance(u, ConfigUnit)), None)
        if config is None or not config.timescale > 0:
            continue
        animation = s.item.name if s.item is not None and s.item.name else s.name
        for q in seqs:
            out.append(SequenceView(q.name, s.name, animation, q.start / config.timescale, q.end / config.timescale))
    return out


# --- signatures --------------------------------------------------------------------------------


@dataclass(frozen=True)
class SignerView:
    keyid: str
    user: str | None
    role: str  # "publisher" or "registry"
    registered_to_owner: bool
    admin: bool  # the key's account is an administrator (who may publish under any owner)
    status: str  # the verifier's word for this signature: "valid", "invalid", ...
    trusted: bool


@dataclass(frozen=True)
class Verification:
    verified: bool  # every check passed and a key registered to the owner signed
    summary: str  # "signature verified" or why not, as a sentence
    signers: tuple[SignerView, ...]
    countersigned: bool
    entries_checked: int


_verifications: _Cache[tuple[str, frozenset[str]], Verification] = _Cache(256)


def verification(registry: Registry, owner: str, name: str, version: str, who: Principal | None) -> Verification:
    """Verify the stored bytes against the keys of who may publish under `owner` (cached per
    blob and key set, so a key registered or revoked since is taken into account)."""
    sha, _size = registry.blob_for(owner, name, version, who, route="page", action="read-metadata")
    admins = _admins(registry)
    rows = registry.list_keys(None)
    known = {r["keyid"]: r["user"] for r in rows}
    trusted = {}
    for row in rows:
        if not row["revoked"] and (row["user"] == owner or row["user"] in admins):
            trusted[row["keyid"]] = load_public_key(row["publicKeyPem"].encode("ascii"), limits=registry.limits)
    key = (sha, frozenset(trusted))
    return _verifications.get_or(key, lambda: _verify(registry, sha, owner, trusted, known, admins))


def _admins(registry: Registry) -> set[str]:
    import sqlalchemy as sa

    from registry import db

    with registry.db.read() as conn:
        return {str(r.name) for r in conn.execute(sa.select(db.accounts.c.name).where(db.accounts.c.admin.is_(True)))}


def _verify(registry: Registry, sha: str, owner: str, trusted: dict[str, Any], known: dict[str, str],
            admins: set[str]) -> Verification:
    registry_keyid = registry.keys.countersign.keyid
    f = registry.blobs.open(sha)
    try:
        result = check_package(f, policy=TrustPolicy(trusted.values()), limits=registry.limits)
    finally:
        f.close()
    signers = []
    for s in result.signatures:
        role = "registry" if s.keyid == registry_keyid else "publisher"
        user = known.get(s.keyid)
        signers.append(SignerView(s.keyid, user, role, user == owner, user in admins, s.status, bool(s.trusted)))
    countersigned = any(s.role == "registry" and s.status == "valid" for s in signers)
    if result.valid and result.trusted:
        summary = "signature verified"
    elif result.valid:
        summary = (f"signature not verified: the signatures are valid, but none is by a key registered to {owner} "
                   "(or to an administrator)")
    else:
        why = result.reasons[0].message if result.reasons else "the package did not verify"
        summary = f"signature not verified: {why}"
    return Verification(bool(result), summary, tuple(signers), countersigned, result.entries_checked)
