"""The signed package manifest (ARF.md section 6): every entry's path, size and SHA-256.

The payload of the signature envelope is the RFC 8785 (JCS) form of

    {"_type": "arfsec/manifest/v1", "package": {"name", "version"}, "avatarId",
     "document": {"path": "arf.json", "size", "sha256"},
     "entries": [{"path", "size", "sha256"}, ...], "created"}

`document` covers `arf.json`; `entries` lists every other entry except the envelope itself,
sorted by the UTF-8 bytes of the path (the container's canonical order), each path once.
Parsing demands that the bytes *are* their own canonical form (one spelling per manifest,
SECURITY.md section 6 and 10 A10), are strict I-JSON (10 A8/A9) and hold exactly these
members: a manifest we do not fully understand is not one we verified.

Example:

    m = Manifest.build("alice/robot", "1.0.0", avatar_id, doc_digest, entry_digests, now)
    payload = m.to_bytes()                  # what gets signed
    assert parse_manifest(payload) == m
"""

from __future__ import annotations

import datetime as dt
import re
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import rfc8785

from arfsec._internal import strictjson
from arfsec.errors import ArfError, ManifestInvalid, ManifestNotCanonical, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = ["DOCUMENT_PATH", "MANIFEST_TYPE", "EntryDigest", "Manifest", "parse_manifest", "validate_package_id"]

MANIFEST_TYPE = "arfsec/manifest/v1"
DOCUMENT_PATH = "arf.json"
_SHA256_HEX = re.compile(r"[0-9a-f]{64}")
_CREATED = re.compile(r"\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}Z")
# Package names are `owner/avatar`; versions are SemVer 2.0 (ECOSYSTEM.md). Confusable and
# case rules belong to the registry; the manifest only refuses what no registry accepts.
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}/[A-Za-z0-9][A-Za-z0-9._-]{0,127}")
_VERSION = re.compile(r"(0|[1-9]\d*)\.(0|[1-9]\d*)\.(0|[1-9]\d*)(?:-[0-9A-Za-z.-]+)?(?:\+[0-9A-Za-z.-]+)?")
_MAX_ID = DEFAULT_LIMITS.max_manifest_id
_MEMBERS = {"_type", "package", "avatarId", "document", "entries", "created"}


@dataclass(frozen=True)
class EntryDigest:
    path: str
    size: int
    sha256: str  # lower-case hex

    def to_obj(self) -> dict[str, Any]:
        return {"path": self.path, "size": self.size, "sha256": self.sha256}


@dataclass(frozen=True)
class Manifest:
    name: str
    version: str
    avatar_id: str
    document: EntryDigest
    entries: tuple[EntryDigest, ...]
    created: str

    @classmethod
    def build(cls, name: str, version: str, avatar_id: str, document: EntryDigest,
              entries: Iterable[EntryDigest], now: dt.datetime | None = None) -> Manifest:
        """A manifest for signing; `entries` in any order (they are sorted here)."""
        validate_package_id(name, version)
        created = (now or dt.datetime.now(dt.UTC)).astimezone(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
        ordered = tuple(sorted(entries, key=lambda e: e.path.encode("utf-8")))
        return cls(name, version, avatar_id, document, ordered, created)

    def to_obj(self) -> dict[str, Any]:
        return {
            "_type": MANIFEST_TYPE,
            "package": {"name": self.name, "version": self.version},
            "avatarId": self.avatar_id,
            "document": self.document.to_obj(),
            "entries": [e.to_obj() for e in self.entries],
            "created": self.created,
        }

    def to_bytes(self) -> bytes:
        """The RFC 8785 canonical bytes: the one spelling of this manifest."""
        return rfc8785.dumps(self.to_obj())

    def entry(self, path: str) -> EntryDigest | None:
        if path == self.document.path:
            return self.document
        return next((e for e in self.entries if e.path == path), None)

    def all_entries(self) -> tuple[EntryDigest, ...]:
        return (self.document, *self.entries)


def validate_package_id(name: str, version: str) -> None:
    """Raise `UsageError` unless `name` is `owner/avatar` and `version` is SemVer."""
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise UsageError(f"package name {name!r} must be owner/avatar (letters, digits, '.', '_', '-')")
    if not isinstance(version, str) or not _VERSION.fullmatch(version) or len(version) > 64:
        raise UsageError(f"version {version!r} is not a SemVer version such as 1.0.0")


def parse_manifest(payload: bytes, *, limits: Limits = DEFAULT_LIMITS) -> Manifest:
    """Check and read the signed payload. Call only after its signatures verified.

    Raises:
        ManifestNotCanonical: not strict I-JSON, or not byte-identical to its RFC 8785 form.
        ManifestInvalid: wrong `_type`, missing or unknown members, or bad values.
    """
    try:
        obj = strictjson.loads(payload, limits=limits)
    except ArfError as e:  # JsonError or LimitExceeded: not I-JSON, so it has no canonical form
        raise ManifestNotCanonical(f"manifest is not strict I-JSON: {e.message}") from None
    try:
        canonical = rfc8785.dumps(obj)
    except (rfc8785.CanonicalizationError, ValueError) as e:
        raise ManifestNotCanonical(f"manifest has no RFC 8785 form: {e}") from None
    if canonical != payload:
        at = next((i for i, (a, b) in enumerate(zip(canonical, payload, strict=False)) if a != b),
                  min(len(canonical), len(payload)))
        raise ManifestNotCanonical(f"manifest bytes are not their RFC 8785 canonical form (first difference at "
                                   f"byte {at}: reordered keys, whitespace or escapes)", offset=at)
    if not isinstance(obj, dict):
        raise ManifestInvalid("the manifest must be a JSON object")
    if obj.get("_type") != MANIFEST_TYPE:
        raise ManifestInvalid(f"unknown manifest type {str(obj.get('_type'))[:64]!r} (expected {MANIFEST_TYPE})",
                              field="_type")
    unknown = sorted(set(obj) - _MEMBERS)
    if unknown:
        raise ManifestInvalid(f"unknown member {unknown[0][:64]!r}", field=unknown[0][:64])
    missing = sorted(_MEMBERS - set(obj))
    if missing:
        raise ManifestInvalid("missing member", field=missing[0])
    package = obj["package"]
    if not isinstance(package, dict) or set(package) != {"name", "version"}:
        raise ManifestInvalid("must be {name, version}", field="package")
    try:
        validate_package_id(package["name"], package["version"])
    except UsageError as e:
        raise ManifestInvalid(e.message, field="package") from None
    avatar_id = obj["avatarId"]
    if not isinstance(avatar_id, str) or not 0 < len(avatar_id) <= _MAX_ID:
        raise ManifestInvalid(f"must be a string of 1..{_MAX_ID} characters", field="avatarId")
    created = obj["created"]
    if not isinstance(created, str) or not _CREATED.fullmatch(created):
        raise ManifestInvalid("must be a UTC time such as 2025-01-31T12:00:00Z", field="created")
    document = _entry(obj["document"], "document")
    if document.path != DOCUMENT_PATH:
        raise ManifestInvalid(f"document path must be {DOCUMENT_PATH!r}", field="document.path")
    raw_entries = obj["entries"]
    if not isinstance(raw_entries, list):
        raise ManifestInvalid("must be a list", field="entries")
    entries = tuple(_entry(e, f"entries[{i}]") for i, e in enumerate(raw_entries))
    return Manifest(package["name"], package["version"], avatar_id, document, entries, created)


def _entry(obj: object, where: str) -> EntryDigest:
    if not isinstance(obj, dict) or set(obj) != {"path", "size", "sha256"}:
        raise ManifestInvalid("must be {path, size, sha256}", field=where)
    path, size, digest = obj["path"], obj["size"], obj["sha256"]
    if not isinstance(path, str) or not path:
        raise ManifestInvalid("path must be a non-empty string", field=f"{where}.path")
    if not isinstance(size, int) or isinstance(size, bool) or size < 0:
        raise ManifestInvalid("size must be a non-negative integer", field=f"{where}.size")
    if not isinstance(digest, str) or not _SHA256_HEX.fullmatch(digest):
        raise ManifestInvalid("sha256 must be 64 lower-case hex digits", field=f"{where}.sha256")
    return EntryDigest(path, size, digest)
