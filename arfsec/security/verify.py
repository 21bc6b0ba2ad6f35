"""Verify a signed package: refuse before trusting anything (ARF.md section 6, SECURITY.md 0 and 10 A).

The steps, in order; each refuses with its own error and nothing after it runs:

1. **Container** (SECURITY.md 0 rule 1; 10 A5, A16): the hardened `ZipReader` (duplicates,
   overlaps, stray or appended bytes, unsafe names), `verify_layout()` (entries back to back),
   `check_canonical_layout()` (the headers are exactly the writer's) and every entry STORED
   (`check_all_stored`): no byte outside the entry contents escapes the signature.
2. **Envelope** (0 rule 3): at most `Limits.max_envelope_size`, strict I-JSON, DSSE shape,
   at most `max_signatures`, one signature per key (`DuplicateSignature`, 10 A12).
3. **Payload type** must be the manifest type (`UnknownPayloadType`).
4. **Signatures** over `PAE(payloadType, payload)` of the payload *as received*, never a
   re-serialisation (STYLE.md 6.4). The key is the trusted key with that id, else the
   envelope's key hint; the algorithm is the key's (10 A11: `UnknownAlgorithm`). Any
   signature that fails is `SignatureInvalid` (10 A2); at least one must verify.
5. **Canonical form**: the payload must be its own RFC 8785 bytes (10 A10:
   `ManifestNotCanonical`), and strict I-JSON (10 A8, A9).
6. **`_type` and shape** (`ManifestInvalid`).
7. **Entry set**: container entries (less the envelope) must equal the manifest's exactly
   (10 A3 `MissingEntry`, A4 `UnexpectedEntry`, `DuplicateEntry`).
8. **Sizes, then SHA-256** of every entry, streamed (10 A1 `SizeMismatch`, `HashMismatch`),
   compared in constant time.
9. **Avatar binding**: `avatarId` must be the document's `metadata.id` (a manifest swapped in
   from another package, 10 B3: `AvatarMismatch`).
10. **Trust** (10 A6): valid signatures by distinct trusted keys must reach the threshold.

Steps 2 to 6 take bytes and return values (`verify_envelope_bytes`): no I/O, so they are
tested straight from bytes. `check_package` is the report (returns a `VerificationResult`);
`verify_package` is the gate (raises). `verify_entry` checks one entry without the rest
(partial access): steps 2 to 7 from the central directory and the envelope, step 8 for that
entry only; it proves the signer vouches for these bytes as that entry, not that the rest of
the container is intact.

Example:

    policy = TrustPolicy([alice_public_key])
    result = check_package("avatar.arf", policy=policy)
    print(result.valid, result.trusted, [r.message for r in result.reasons])
    verify_package("avatar.arf", policy=policy)          # raises unless valid and trusted
"""

from __future__ import annotations

import hmac
import logging
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Literal

from arfsec.container import ZipReader
from arfsec.container.writer import check_canonical_layout
from arfsec.errors import (
    ArfError,
    AvatarMismatch,
    ContainerNotCanonical,
    DuplicateEntry,
    HashMismatch,
    MalformedError,
    MissingEntry,
    NotSigned,
    SignatureInvalid,
    SizeMismatch,
    UnexpectedEntry,
    UnknownAlgorithm,
    UnknownPayloadType,
    UntrustedSigner,
    UsageError,
    VerificationError,
)
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.security._hashing import Digest, ReaderPool, default_workers, digest_entries
from arfsec.security._package_io import digest_bytes, read_document, read_envelope, signed_avatar_id
from arfsec.security.dsse import ENVELOPE_PATH, PAYLOAD_TYPE, Envelope, pae, parse_envelope
from arfsec.security.manifest import DOCUMENT_PATH, EntryDigest, Manifest, parse_manifest
from arfsec.security.trust import TrustPolicy

__all__ = [
    "Reason",
    "SignatureCheck",
    "VerificationResult",
    "VerifiedEntry",
    "VerifiedEnvelope",
    "check_entry_set",
    "check_package",
    "verify_entry",
    "verify_envelope_bytes",
    "verify_package",
]

logger = logging.getLogger(__name__)

Source = str | os.PathLike[str] | bytes | bytearray | memoryview | BinaryIO
SignatureStatus = Literal["valid", "unknown_key"]


# --- results -----------------------------------------------------------------------------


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
class Reason:
    """Why verification failed or trust was not reached: the error's code, message and context."""

    code: str
    message: str
    context: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def of(cls, error: ArfError) -> Reason:
        return cls(error.code, error.message, dict(error.context))

    def to_dict(self) -> dict[str, Any]:
        return {"code": self.code, "message": self.message, **self.context}


@dataclass
class VerificationResult:
    """A report: *valid* (every check passed, at least one signature verifies) apart from
    *trusted* (valid, and enough trusted keys signed). `bool(result)` is both.

    `error` is the exception that stopped verification, if any; `verify_package` raises it.
    """

    valid: bool = False
    trusted: bool = False
    threshold: int = 1
    manifest: Manifest | None = None
    signatures: list[SignatureCheck] = field(default_factory=list)
    reasons: list[Reason] = field(default_factory=list)
    entries_checked: int = 0
    error: ArfError | None = field(default=None, repr=False)

    def __bool__(self) -> bool:
        return self.valid and self.trusted

    @property
    def trusted_signers(self) -> list[str]:
        return [s.keyid for s in self.signatures if s.status == "valid" and s.trusted]

    @property
    def exit_code(self) -> int:
        """`arf verify`: 0 verified and trusted, 3 valid but untrusted, 4 invalid, 1 malformed."""
        if self.trusted:
            return 0
        if self.valid:
            return 3
        if isinstance(self.error, MalformedError):
            return 1
        return 4

    @property
    def status(self) -> str:
        return {0: "trusted", 3: "valid_untrusted", 4: "invalid", 1: "malformed"}[self.exit_code]

    def raise_for_status(self) -> None:
        """The gate: raise the stopping error, or `UntrustedSigner` when only valid."""
        if self.error is not None:
            raise self.error
        if not self.trusted:
            have = len(self.trusted_signers)
            raise UntrustedSigner(f"signatures are valid, but {have} of the required {self.threshold} come "
                                  "from trusted keys", trusted=have, threshold=self.threshold)

    def to_dict(self) -> dict[str, Any]:
        m = self.manifest
        return {
            "status": self.status,
            "valid": self.valid,
            "trusted": self.trusted,
            "threshold": self.threshold,
            "trusted_signatures": len(self.trusted_signers),
            "package": {"name": m.name, "version": m.version} if m else None,
            "avatarId": m.avatar_id if m else None,
            "created": m.created if m else None,
            "entries_checked": self.entries_checked,
            "signatures": [s.to_dict() for s in self.signatures],
            "reasons": [r.to_dict() for r in self.reasons],
        }


@dataclass(frozen=True)
class VerifiedEnvelope:
    """Steps 2 to 6 passed: the manifest is signed, canonical and well formed."""

    envelope: Envelope
    manifest: Manifest
    signatures: tuple[SignatureCheck, ...]


@dataclass(frozen=True)
class VerifiedEntry:
    """One entry verified by `verify_entry`, with the manifest that vouches for it."""

    name: str
    data: bytes
    manifest: Manifest
    signatures: tuple[SignatureCheck, ...]


# --- steps 2 to 6: bytes in, values out (no I/O) ------------------------------------------


def verify_envelope_bytes(raw: bytes, policy: TrustPolicy, *, limits: Limits = DEFAULT_LIMITS) -> VerifiedEnvelope:
    """Steps 2 to 6 of the module docstring on the envelope's bytes.

    Raises the step's error: `LimitExceeded`, `JsonError`, `EnvelopeMalformed`,
    `DuplicateSignature`, `UnknownPayloadType`, `UnknownAlgorithm`, `SignatureInvalid`,
    `ManifestNotCanonical`, `ManifestInvalid`.
    """
    envelope = parse_envelope(raw, limits=limits)  # step 2 (SECURITY.md 10 A12 at parse time)
    if envelope.payload_type != PAYLOAD_TYPE:  # step 3
        raise UnknownPayloadType(f"payloadType {envelope.payload_type[:80]!r} is not {PAYLOAD_TYPE!r}")
    signatures = _check_signatures(envelope, policy)  # step 4, before the payload is parsed
    manifest = parse_manifest(envelope.payload, limits=limits)  # steps 5 and 6
    return VerifiedEnvelope(envelope, manifest, signatures)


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
            raise SignatureInvalid(f"signature by key {sig.keyid} does not verify", keyid=sig.keyid)
        trusted = trusted_key is not None
        checks.append(SignatureCheck(sig.keyid, "valid", trusted, key.type,
                                     None if trusted else "valid, but the key is not trusted"))
    if not any(c.status == "valid" for c in checks):
        raise SignatureInvalid("no signature could be verified: none is by a known key")
    return tuple(checks)


def check_all_stored(reader: ZipReader) -> None:
    """Step 1, last rule: a signed package stores every entry uncompressed.

    DEFLATE data has bits that decode to nothing (the padding of the final byte) and many
    encodings of the same bytes; none is covered by a content hash. `sign_package` writes
    every entry STORED, so together with the canonical layout no byte escapes the signature.
    """
    for info in reader.entries:
        if info.method != 0:
            raise ContainerNotCanonical("a signed package must store every entry uncompressed (DEFLATE bits are "
                                        "not covered by the signature)", entry=info.name, offset=info.offset)


def check_entry_set(manifest: Manifest, names: list[str]) -> None:
    """Step 7: the container's entries, less the envelope, are exactly the manifest's."""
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
    present = set(names) - {ENVELOPE_PATH}
    for e in manifest.all_entries():
        if e.path not in present:
            extra = sorted(present - listed)
            raise MissingEntry("the manifest lists an entry the package does not hold", entry=e.path,
                               unexpected=extra[:5] or None)
    for name in names:
        if name not in listed and name != ENVELOPE_PATH:
            raise UnexpectedEntry("the package holds an entry the manifest does not list", entry=name)


def check_digest(expected: EntryDigest, actual: Digest) -> None:
    """Step 8 for one entry; the digest comparison takes constant time."""
    if actual.size != expected.size:
        raise SizeMismatch("entry size differs from the signed manifest", entry=expected.path,
                           expected=expected.size, actual=actual.size)
    if not hmac.compare_digest(actual.sha256.hex(), expected.sha256):
        raise HashMismatch("entry bytes differ from the signed manifest (sha256)", entry=expected.path)


def check_avatar(manifest: Manifest, document_id: object) -> None:
    """Step 9: the signature is for this avatar (SECURITY.md 10 B3: no manifest swap-in)."""
    if not isinstance(document_id, str) or not hmac.compare_digest(document_id.encode(), manifest.avatar_id.encode()):
        raise AvatarMismatch(f"the manifest is for avatar {manifest.avatar_id!r}, the document's metadata.id is "
                             f"{str(document_id)[:80]!r}", avatarId=manifest.avatar_id)


# --- the orchestrator (I/O) ----------------------------------------------------------------


@contextmanager
def _opened(source: Source, limits: Limits) -> Iterator[tuple[ZipReader, Path | None, BinaryIO | None]]:
    """A reader on `source`; for paths, also the path and our own handle (for extra readers)."""
    if isinstance(source, str | os.PathLike):
        path = Path(source)
        try:
            f: BinaryIO = open(path, "rb", buffering=0)  # noqa: SIM115 (entered by the with below)
        except FileNotFoundError:
            raise UsageError(f"{path} does not exist") from None
        except OSError as e:
            raise UsageError(f"cannot open {path}: {e.strerror}") from None
        with f, ZipReader(f, limits=limits) as reader:
            yield reader, path, f
    else:
        with ZipReader(source, limits=limits) as reader:
            yield reader, None, None


class _Verification:
    """One run of the steps; keeps what was learnt so a failure still reports it."""

    def __init__(self, policy: TrustPolicy, limits: Limits) -> None:
        self.policy = policy
        self.limits = limits
        self.result = VerificationResult(threshold=policy.threshold)

    def run(self, reader: ZipReader, path: Path | None, fileobj: BinaryIO | None, workers: int) -> None:
        limits = self.limits
        # Step 1: the container, before anything inside it is believed.
        reader.verify_layout()
        if ENVELOPE_PATH not in reader:  # say "unsigned" rather than "not a signed layout"
            raise NotSigned(f"the package has no signature ({ENVELOPE_PATH})")
        check_canonical_layout(reader)
        check_all_stored(reader)
        # Steps 2-6: envelope, payload type, signatures, canonical form, _type.
        verified = verify_envelope_bytes(read_envelope(reader, limits), self.policy, limits=limits)
        manifest = verified.manifest
        self.result.manifest = manifest
        self.result.signatures = list(verified.signatures)
        # Step 7: entry set.
        names = reader.names()
        check_entry_set(manifest, names)
        # Step 8: sizes from the central directory first (cheap), then every digest.
        for e in manifest.all_entries():
            declared = reader.info(e.path).size
            if declared != e.size:
                raise SizeMismatch("entry size differs from the signed manifest", entry=e.path,
                                   expected=e.size, actual=declared)
        document = read_document(reader, limits)
        check_digest(manifest.document, digest_bytes(document))
        with ReaderPool(reader, path, fileobj, workers, limits) as pool:
            digests = digest_entries(pool.readers, [e.path for e in manifest.entries])
        for e in manifest.entries:
            check_digest(e, digests[e.path])
        self.result.entries_checked = len(manifest.entries) + 1
        # Step 9: this avatar's signature (parsed only now that its bytes are the signed ones).
        check_avatar(manifest, signed_avatar_id(document, limits))
        # Step 10: trust.
        self.result.valid = True
        self._evaluate_trust()

    def _evaluate_trust(self) -> None:
        have = len(self.result.trusted_signers)
        self.result.trusted = have >= self.policy.threshold and bool(self.policy.keys)
        if not self.result.trusted:
            self.result.reasons.append(Reason("untrusted_signer",
                                              f"{have} of the required {self.policy.threshold} signatures are by "
                                              "trusted keys", {"trusted": have, "threshold": self.policy.threshold}))


def check_package(source: Source, *, policy: TrustPolicy | None = None, limits: Limits = DEFAULT_LIMITS,
                  workers: int | None = None) -> VerificationResult:
    """The report: run every step and return what was found; never raises for bad packages.

    Args:
        source: a path (verified with `workers` threads), bytes, or a seekable binary file.
        policy: the trusted keys and threshold; None trusts nobody (validity is still checked).
        workers: hashing threads for a path source; default one per CPU, up to 8.

    Raises:
        UsageError: the path does not exist or cannot be opened.
    """
    policy = policy or TrustPolicy()
    run = _Verification(policy, limits)
    try:
        with _opened(source, limits) as (reader, path, fileobj):
            run.run(reader, path, fileobj, workers or default_workers())
    except (MalformedError, VerificationError) as e:
        run.result.valid = run.result.trusted = False
        run.result.error = e
        run.result.reasons.insert(0, Reason.of(e))
        logger.info("verification failed: %s", e.message)
    return run.result


def verify_package(source: Source, *, policy: TrustPolicy | None = None, limits: Limits = DEFAULT_LIMITS,
                   workers: int | None = None) -> Manifest:
    """The gate: return the verified manifest, or raise.

    Raises:
        MalformedError: the container, envelope or document is broken or hostile.
        VerificationError: the step that failed (see the module docstring);
            `UntrustedSigner` when valid but the threshold of trusted keys is not met.
    """
    result = check_package(source, policy=policy, limits=limits, workers=workers)
    result.raise_for_status()
    assert result.manifest is not None
    return result.manifest


def verify_entry(source: Source, name: str, *, policy: TrustPolicy, limits: Limits = DEFAULT_LIMITS) -> VerifiedEntry:
    """Partial access: verify the manifest signature, then only `name`'s bytes, and return them.

    Reads the end records, the central directory, the envelope and that one entry: nothing
    else. The container-wide checks of step 1 (`verify_layout`, canonical layout) need every
    local header, so they are left to a full `verify_package`; the reader's open-time checks
    (duplicates, overlaps, unsafe names) and the entry's own header check still apply.

    Raises as `verify_package`, and `EntryNotFound` when the package has no such entry.
    """
    with _opened(source, limits) as (reader, _path, _f):
        verified = verify_envelope_bytes(read_envelope(reader, limits), policy, limits=limits)
        manifest = verified.manifest
        check_entry_set(manifest, reader.names())
        expected = manifest.entry(name)
        if expected is None:
            raise UnexpectedEntry("the manifest does not list this entry", entry=name)
        if reader.info(name).size != expected.size:
            raise SizeMismatch("entry size differs from the signed manifest", entry=name,
                               expected=expected.size, actual=reader.info(name).size)
        data = read_document(reader, limits) if name == DOCUMENT_PATH else reader.read(name)
        check_digest(expected, digest_bytes(data))
        if name == DOCUMENT_PATH:
            check_avatar(manifest, signed_avatar_id(data, limits))
    result = VerificationResult(threshold=policy.threshold, manifest=manifest, signatures=list(verified.signatures),
                                valid=True, entries_checked=1)
    run = _Verification(policy, limits)
    run.result = result
    run._evaluate_trust()
    result.raise_for_status()
    return VerifiedEntry(name, data, manifest, verified.signatures)
