"""Verification's checks without I/O: bytes and container facts in, decisions out.

The split is python-tuf's (`trusted_metadata_set` decides, `updater` fetches): this module
never opens, seeks or reads anything, so every check is tested straight from bytes and the
same rules serve a file on disk, an HTTP Range file, a partial package and signing's own
countersignature check. The driver that reads (`arfsec.security.verify`) feeds it in this
order, and each method refuses with its step's error; nothing after a refusal runs:

1. `check_container(entries)`: every entry STORED (the rest of step 1, layout and canonical
   headers, needs local headers: the driver asks the reader for it);
2. `load_envelope(raw)`: steps 2 to 6 (envelope, payload type, signatures, canonical
   manifest, `_type`) plus the canonical envelope rule: the envelope file must be
   byte-identical to its canonical serialisation (`EnvelopeNotCanonical`);
3. `check_entry_set(names, sizes, complete=...)`: step 7 and the central-directory half of
   step 8 (sizes). Entries the manifest lists but the container lacks make a *partial*
   package, which is valid but never complete (`missing`); with `complete=True`, or when
   `arf.json` itself is absent, that is `MissingEntry`;
4. `check_document(raw)`: step 8 for `arf.json` and step 9 (the avatar binding);
5. `check_entry(name, digest)`: step 8 for one entry, in constant time;
6. `decide_trust()`: step 10.

Example:

    core = VerificationCore(policy, limits)
    core.check_container(reader.entries)
    verified = core.load_envelope(envelope_bytes)
    core.check_entry_set(reader.names(), sizes, complete=False)
    core.check_document(arf_json_bytes)
    core.check_entry("meshes/body.glb", digest_of(body_bytes))
    decision = core.decide_trust()
"""

from __future__ import annotations

import hashlib
import hmac
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from arfsec.container import EntryInfo
from arfsec.errors import (
    AvatarMismatch,
    ContainerNotCanonical,
    DuplicateEntry,
    EnvelopeNotCanonical,
    HashMismatch,
    MissingEntry,
    SignatureInvalid,
    SizeMismatch,
    UnexpectedEntry,
    UnknownAlgorithm,
    UnknownPayloadType,
)
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.security._hashing import Digest
from arfsec.security.dsse import ENVELOPE_PATH, PAYLOAD_TYPE, Envelope, pae, parse_envelope
from arfsec.security.manifest import DOCUMENT_PATH, EntryDigest, Manifest, parse_manifest
from arfsec.security.trust import TrustPolicy

__all__ = [
    "SignatureCheck",
    "TrustDecision",
    "VerificationCore",
    "VerifiedEnvelope",
    "check_digest",
    "verify_envelope_bytes",
]

SignatureStatus = Literal["valid", "unknown_key"]


@dataclass(frozen=True)
class SignatureCheck:
    """The outcome for one signature of the envelope."""

    keyid: str
    status: SignatureStatus
    trusted: bool
    key_type: str | None
    reason: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"keyid": self.keyid, "type": self.key_type, "status": self.status, "trusted": self.trusted,
                "reason": self.reason}


@dataclass(frozen=True)
class VerifiedEnvelope:
    """Steps 2 to 6 passed: the manifest is signed, canonical and well formed."""

    envelope: Envelope
    manifest: Manifest
    signatures: tuple[SignatureCheck, ...]
    #: SHA-256 (hex) of the envelope entry's bytes: what a registry's TUF target pins.
    envelope_sha256: str


@dataclass(frozen=True)
class TrustDecision:
    """Step 10: how many distinct trusted keys signed, against the policy's threshold."""

    trusted: bool
    threshold: int
    trusted_signers: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"trusted": self.trusted, "threshold": self.threshold, "trusted_signers": list(self.trusted_signers)}


def verify_envelope_bytes(raw: bytes, policy: TrustPolicy, *, limits: Limits = DEFAULT_LIMITS) -> VerifiedEnvelope:
    """Steps 2 to 6 on the envelope's bytes, and the canonical envelope rule.

    Raises the step's error: `LimitExceeded`, `JsonError`, `EnvelopeMalformed`,
    `DuplicateSignature`, `UnknownPayloadType`, `UnknownAlgorithm`, `SignatureInvalid`,
    `EnvelopeNotCanonical`, `ManifestNotCanonical`, `ManifestInvalid`.
    """
    envelope = parse_envelope(raw, limits=limits)  # step 2 (SECURITY.md 10 A12 at parse time)
    if envelope.payload_type != PAYLOAD_TYPE:  # step 3
        raise UnknownPayloadType(f"payloadType {envelope.payload_type[:80]!r} is not {PAYLOAD_TYPE!r}")
    signatures = _check_signatures(envelope, policy)  # step 4, before the payload is parsed
    _check_canonical_envelope(raw, envelope)
    manifest = parse_manifest(envelope.payload, limits=limits)  # steps 5 and 6
    return VerifiedEnvelope(envelope, manifest, signatures, hashlib.sha256(raw).hexdigest())


def _check_canonical_envelope(raw: bytes, envelope: Envelope) -> None:
    """One spelling per envelope: whitespace, member order, an unknown extension, a key
    hint's extra member or changed `kid` all give a different file with the same signatures,
    which the promise "no byte changes unnoticed" forbids. Checked after the signatures, so
    a forged envelope is reported as forged, not as badly formatted."""
    canonical = envelope.to_json()
    if raw == canonical:
        return
    at = next((i for i, (a, b) in enumerate(zip(raw, canonical, strict=False)) if a != b),
              min(len(raw), len(canonical)))
    raise EnvelopeNotCanonical(f"the envelope is not its canonical serialisation (first difference at byte {at}: "
                               "whitespace, member order, an unknown member or a changed key hint)", offset=at)


def _check_signatures(envelope: Envelope, policy: TrustPolicy) -> tuple[SignatureCheck, ...]:
    message = pae(envelope.payload_type, envelope.payload)
    checks: list[SignatureCheck] = []
    for sig in envelope.signatures:
        trusted_key = policy.key(sig.keyid)
        # The pinned key decides the algorithm; the hint is only a fallback for "valid".
        key = trusted_key or sig.key_hint
        if key is None:
            checks.append(SignatureCheck(sig.keyid, "unknown_key", False, None,
                                         "no trusted key has this id and the envelope carries no key"))
            continue
        if not key.can_sign:
            raise UnknownAlgorithm(f"key {sig.keyid} is a {key.type} key, which cannot sign", keyid=sig.keyid)
        if not key.verify(sig.sig, message):
            raise SignatureInvalid(f"signature by key {sig.keyid} does not verify (a P-256 signature must "
                                   "also be low-s)" if key.type == "p256" else
                                   f"signature by key {sig.keyid} does not verify", keyid=sig.keyid)
        trusted = trusted_key is not None
        checks.append(SignatureCheck(sig.keyid, "valid", trusted, key.type,
                                     None if trusted else "valid, but the key is not trusted"))
    if not any(c.status == "valid" for c in checks):
        raise SignatureInvalid("no signature could be verified: none is by a known key")
    return tuple(checks)


def check_digest(expected: EntryDigest, actual: Digest) -> None:
    """Step 8 for one entry; the digest comparison takes constant time."""
    if actual.size != expected.size:
        raise SizeMismatch("entry size differs from the signed manifest", entry=expected.path,
                           expected=expected.size, actual=actual.size)
    if not hmac.compare_digest(actual.sha256.hex(), expected.sha256):
        raise HashMismatch("entry bytes differ from the signed manifest (sha256)", entry=expected.path)


def check_all_stored(entries: Iterable[EntryInfo]) -> None:
    """Step 1, last rule: a signed package stores every entry uncompressed.

    DEFLATE data has bits that decode to nothing (the padding of the final byte) and many
    encodings of the same bytes; none is covered by a content hash. `sign_package` writes
    every entry STORED, so together with the canonical layout no byte escapes the signature.
    """
    for info in entries:
        if info.method != 0:
            raise ContainerNotCanonical("a signed package must store every entry uncompressed (DEFLATE bits are "
                                        "not covered by the signature)", entry=info.name, offset=info.offset)


def check_manifest_order(manifest: Manifest) -> None:
    """The manifest lists each path once, the envelope never, `entries` sorted by UTF-8 bytes."""
    listed: set[str] = set()
    for e in manifest.all_entries():
        if e.path in listed or e.path == ENVELOPE_PATH:
            raise DuplicateEntry("the manifest lists an entry twice", entry=e.path)
        listed.add(e.path)
    previous = b""
    for e in manifest.entries:  # canonical order; the document is not in `entries`
        key = e.path.encode("utf-8")
        if key <= previous and previous:
            raise DuplicateEntry("manifest entries are not sorted by path", entry=e.path)
        previous = key


def check_avatar(manifest: Manifest, document_id: object) -> None:
    """Step 9: the signature is for this avatar (SECURITY.md 10 B3: no manifest swap-in)."""
    if not isinstance(document_id, str) or not hmac.compare_digest(document_id.encode(), manifest.avatar_id.encode()):
        raise AvatarMismatch(f"the manifest is for avatar {manifest.avatar_id!r}, the document's metadata.id is "
                             f"{str(document_id)[:80]!r}", avatarId=manifest.avatar_id)


class VerificationCore:
    """One verification's state: what has been checked so far, and the manifest once signed.

    Methods must be called in the module docstring's order; each refuses with its step's
    error. After `check_entry_set`, `expected(name)` is the manifest's digest for any entry
    the container holds, which is what a verified reader checks every read against.
    """

    def __init__(self, policy: TrustPolicy, limits: Limits = DEFAULT_LIMITS) -> None:
        self.policy = policy
        self.limits = limits
        self.envelope: VerifiedEnvelope | None = None
        self.missing: tuple[str, ...] = ()
        self.document_checked = False
        self._by_path: dict[str, EntryDigest] = {}

    @property
    def manifest(self) -> Manifest | None:
        return self.envelope.manifest if self.envelope else None

    def check_container(self, entries: Iterable[EntryInfo]) -> None:
        check_all_stored(entries)

    def load_envelope(self, raw: bytes) -> VerifiedEnvelope:
        self.envelope = verify_envelope_bytes(raw, self.policy, limits=self.limits)
        return self.envelope

    def check_entry_set(self, names: Sequence[str], sizes: Mapping[str, int], *, complete: bool) -> tuple[str, ...]:
        """Step 7 and the sizes of step 8; returns the listed entries the container lacks."""
        manifest = self._signed()
        check_manifest_order(manifest)
        self._by_path = {e.path: e for e in manifest.all_entries()}
        present = set(names)
        missing = tuple(e.path for e in manifest.all_entries() if e.path not in present)
        unexpected = [n for n in names if n not in self._by_path and n != ENVELOPE_PATH]
        # A listed entry replaced by an unlisted one is a rename, reported as what is missing;
        # a subset of the listed entries is a partial package (valid, never complete).
        if missing and (complete or DOCUMENT_PATH in missing or unexpected):
            raise MissingEntry("the manifest lists an entry the package does not hold", entry=missing[0],
                               missing=len(missing), unexpected=sorted(unexpected)[:5] or None)
        if unexpected:
            raise UnexpectedEntry("the package holds an entry the manifest does not list", entry=unexpected[0])
        for e in manifest.all_entries():
            declared = sizes.get(e.path)
            if declared is not None and declared != e.size:
                raise SizeMismatch("entry size differs from the signed manifest", entry=e.path,
                                   expected=e.size, actual=declared)
        self.missing = missing
        return missing

    def expected(self, name: str) -> EntryDigest:
        found = self._by_path.get(name)
        if found is None:
            raise UnexpectedEntry("the signed manifest does not list this entry", entry=name)
        return found

    def check_document(self, raw: bytes) -> None:
        from arfsec.security._package_io import digest_bytes, signed_avatar_id

        manifest = self._signed()
        check_digest(manifest.document, digest_bytes(raw))
        check_avatar(manifest, signed_avatar_id(raw, self.limits))
        self.document_checked = True

    def check_entry(self, name: str, digest: Digest) -> None:
        check_digest(self.expected(name), digest)

    def decide_trust(self) -> TrustDecision:
        assert self.envelope is not None and self.document_checked, "decide_trust before the document is checked"
        signers = tuple(s.keyid for s in self.envelope.signatures if s.status == "valid" and s.trusted)
        trusted = len(signers) >= self.policy.threshold and bool(self.policy.keys)
        return TrustDecision(trusted, self.policy.threshold, signers)

    def _signed(self) -> Manifest:
        if self.envelope is None:
            raise AssertionError("the envelope must be verified first")
        return self.envelope.manifest
