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

Every check lives in `arfsec.security.verify_core`, which does no I/O (python-tuf's
`trusted_metadata_set`); this module is the driver that reads (its `updater`): it opens the
source once, asks the reader for bytes and container facts, and feeds the core in order. The
envelope must also be byte-identical to its canonical serialisation (step 2,
`EnvelopeNotCanonical`), and P-256 signatures low-s (step 4).

A *partial* package holds `arf.json`, the envelope and a subset of the signed entries (what
`arfsec.extract_partial` writes for one LOD): step 7 accepts it as valid and reports the
entries it lacks (`VerificationResult.partial`, `.missing`) when asked with `complete=False`
(what `arf verify` does); it is never reported complete, and the library default
`complete=True` (`arf verify --complete`) refuses it with `MissingEntry`.

`check_package` is the report (returns a `VerificationResult`); `verify_package` is the gate
(raises); both want complete packages unless called with `complete=False`; `verify_reader` runs the steps on a
reader the caller opened (signing's countersignature check). `verify_entry` checks one
entry without the rest. For using what was verified, `arfsec.security.verified` gives a
handle whose every read is checked against the manifest.

Example:

    policy = TrustPolicy([alice_public_key])
    result = check_package("avatar.arf", policy=policy)
    print(result.valid, result.trusted, [r.message for r in result.reasons])
    verify_package("avatar.arf", policy=policy)          # raises unless valid and trusted
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, cast

from arfsec.container import ZipReader
from arfsec.container.isobmff.magic import zip_form
from arfsec.container.received import RangeDigest
from arfsec.container.writer import check_canonical_layout
from arfsec.errors import (
    ArfError,
    MalformedError,
    NotSigned,
    SizeMismatch,
    UnexpectedEntry,
    UntrustedSigner,
    UsageError,
    VerificationError,
)
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.security._hashing import ReaderPool, default_workers, digest_entries
from arfsec.security._package_io import digest_bytes, read_document, read_envelope, signed_avatar_id
from arfsec.security.dsse import ENVELOPE_PATH
from arfsec.security.manifest import DOCUMENT_PATH, Manifest
from arfsec.security.trust import TrustPolicy
from arfsec.security.verify_core import (
    SignatureCheck,
    TrustDecision,
    VerificationCore,
    VerifiedEnvelope,
    check_avatar,
    check_digest,
    verify_envelope_bytes,
)

__all__ = [
    "Reason",
    "SignatureCheck",
    "TrustDecision",
    "VerificationResult",
    "VerifiedEntry",
    "VerifiedEnvelope",
    "check_package",
    "open_source",
    "verify_entry",
    "verify_envelope_bytes",
    "verify_package",
    "verify_reader",
]

logger = logging.getLogger(__name__)

Source = str | os.PathLike[str] | bytes | bytearray | memoryview | BinaryIO


# --- results -----------------------------------------------------------------------------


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

    `partial` is True for a valid package that holds only some of the signed entries
    (`missing` lists the others): valid, possibly trusted, never complete.
    `error` is the exception that stopped verification, if any; `verify_package` raises it.
    """

    valid: bool = False
    trusted: bool = False
    threshold: int = 1
    manifest: Manifest | None = None
    signatures: list[SignatureCheck] = field(default_factory=list)
    reasons: list[Reason] = field(default_factory=list)
    entries_checked: int = 0
    missing: list[str] = field(default_factory=list)
    envelope_sha256: str | None = None
    error: ArfError | None = field(default=None, repr=False)

    def __bool__(self) -> bool:
        return self.valid and self.trusted

    @property
    def partial(self) -> bool:
        return self.valid and bool(self.missing)

    @property
    def complete(self) -> bool:
        return self.valid and not self.missing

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
            "complete": self.complete,
            "partial": self.partial,
            "missing": list(self.missing),
            "threshold": self.threshold,
            "trusted_signatures": len(self.trusted_signers),
            "package": {"name": m.name, "version": m.version} if m else None,
            "avatarId": m.avatar_id if m else None,
            "created": m.created if m else None,
            "envelope_sha256": self.envelope_sha256,
            "entries_checked": self.entries_checked,
            "signatures": [s.to_dict() for s in self.signatures],
            "reasons": [r.to_dict() for r in self.reasons],
        }


@dataclass(frozen=True)
class VerifiedEntry:
    """One entry verified by `verify_entry`, with the manifest that vouches for it."""

    name: str
    data: bytes
    manifest: Manifest
    signatures: tuple[SignatureCheck, ...]


# --- the driver (I/O) ----------------------------------------------------------------------


@contextmanager
def open_source(source: Source, limits: Limits) -> Iterator[tuple[ZipReader, BinaryIO | None]]:
    """A reader on `source`, opened once; for a path, also our own handle on it.

    A path is opened here, once, and everything after (extra hashing readers included) reads
    that descriptor: nothing is opened again by name, so a file renamed over the path
    meanwhile is never read.
    """
    if isinstance(source, str | os.PathLike):
        path = Path(source)
        try:
            f: BinaryIO = open(path, "rb", buffering=0)  # noqa: SIM115 (entered by the with below)
        except FileNotFoundError:
            raise UsageError(f"{path} does not exist") from None
        except IsADirectoryError:
            raise UsageError(f"{path} is a directory, not a package") from None
        except OSError as e:
            raise UsageError(f"cannot open {path}: {e.strerror}") from None
        with f, zip_form(f, limits=limits) as z, ZipReader(z, limits=limits) as reader:
            yield reader, cast(BinaryIO, z)
    else:
        with zip_form(source, limits=limits) as z, ZipReader(z, limits=limits) as reader:
            yield reader, None


def verify_reader(reader: ZipReader, policy: TrustPolicy, *, fileobj: BinaryIO | None = None,
                  limits: Limits = DEFAULT_LIMITS, workers: int | None = None, complete: bool = True,
                  result: VerificationResult | None = None,
                  received: Mapping[int, RangeDigest] | None = None) -> VerificationResult:
    """Steps 1 to 10 on an open reader; raises the first failing step's error.

    Untrusted is not an error here (the result says so). `fileobj` is the reader's own file
    (for hashing on several threads over its descriptor); `result`, when given, is filled in
    as the steps go, so a failure still reports what was learnt. `received`: digests of this
    file's byte ranges computed as it was written (`arfsec.container.received`); an entry whose
    data is exactly one of them is checked against it instead of being read again.
    """
    core = VerificationCore(policy, limits)
    res = result if result is not None else VerificationResult(threshold=policy.threshold)
    # Step 1: the container, before anything inside it is believed.
    reader.verify_layout()
    if ENVELOPE_PATH not in reader:  # say "unsigned" rather than "not a signed layout"
        raise NotSigned(f"the package has no signature ({ENVELOPE_PATH})")
    check_canonical_layout(reader)
    core.check_container(reader.entries)
    # Steps 2-6: envelope, payload type, signatures, canonical forms, _type.
    verified = core.load_envelope(read_envelope(reader, limits))
    res.manifest = verified.manifest
    res.signatures = list(verified.signatures)
    res.envelope_sha256 = verified.envelope_sha256
    # Step 7 and the sizes of step 8, from the central directory.
    names = reader.names()
    missing = core.check_entry_set(names, {n: reader.info(n).size for n in names}, complete=complete)
    # Step 8 for arf.json, and step 9 (parsed only now that its bytes are the signed ones).
    core.check_document(read_document(reader, limits))
    # Step 8: every other entry the package holds, streamed.
    present = [e.path for e in verified.manifest.entries if e.path not in set(missing)]
    with ReaderPool(reader, fileobj, workers or default_workers(), limits) as pool:
        digests = digest_entries(pool.readers, present, received)
    for name in present:
        core.check_entry(name, digests[name])
    res.entries_checked = len(present) + 1
    res.missing = list(missing)
    # Step 10: trust.
    res.valid = True
    _record_trust(res, core.decide_trust())
    return res


def _record_trust(res: VerificationResult, decision: TrustDecision) -> None:
    res.trusted = decision.trusted
    if not decision.trusted:
        have = len(decision.trusted_signers)
        res.reasons.append(Reason("untrusted_signer", f"{have} of the required {decision.threshold} signatures are "
                                  "by trusted keys", {"trusted": have, "threshold": decision.threshold}))


def check_package(source: Source, *, policy: TrustPolicy | None = None, limits: Limits = DEFAULT_LIMITS,
                  workers: int | None = None, complete: bool = True) -> VerificationResult:
    """The report: run every step and return what was found; never raises for bad packages.

    Args:
        source: a path (opened once; hashed with `workers` threads over that descriptor),
            bytes, or a seekable binary file.
        policy: the trusted keys and threshold; None trusts nobody (validity is still checked).
        workers: hashing threads for a path source; default one per CPU, up to 8.
        complete: refuse a partial package (`MissingEntry`, the default: a caller that only
            looks at `valid` never takes a part for the whole); False reports it as valid
            and `partial`, with `missing` (what `arf verify` does unless `--complete`).

    Raises:
        UsageError: the path does not exist or cannot be opened.
    """
    policy = policy or TrustPolicy()
    result = VerificationResult(threshold=policy.threshold)
    try:
        with open_source(source, limits) as (reader, fileobj):
            verify_reader(reader, policy, fileobj=fileobj, limits=limits, workers=workers, complete=complete,
                          result=result)
    except (MalformedError, VerificationError) as e:
        result.valid = result.trusted = False
        result.error = e
        result.reasons.insert(0, Reason.of(e))
        logger.info("verification failed: %s", e.message)
    return result


def verify_package(source: Source, *, policy: TrustPolicy | None = None, limits: Limits = DEFAULT_LIMITS,
                   workers: int | None = None, complete: bool = True) -> Manifest:
    """The gate: return the verified manifest, or raise.

    Raises:
        MalformedError: the container, envelope or document is broken or hostile.
        VerificationError: the step that failed (see the module docstring);
            `UntrustedSigner` when valid but the threshold of trusted keys is not met;
            `MissingEntry` for a partial package unless `complete=False`.
    """
    result = check_package(source, policy=policy, limits=limits, workers=workers, complete=complete)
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
    core = VerificationCore(policy, limits)
    with open_source(source, limits) as (reader, _f):
        core.check_container(reader.entries)
        verified = core.load_envelope(read_envelope(reader, limits))
        manifest = verified.manifest
        names = reader.names()
        core.check_entry_set(names, {n: reader.info(n).size for n in names}, complete=False)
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
                                valid=True, entries_checked=1, envelope_sha256=verified.envelope_sha256)
    core.document_checked = True  # trust needs no document: the entry's own bytes are what is vouched for
    _record_trust(result, core.decide_trust())
    result.raise_for_status()
    return VerifiedEntry(name, data, manifest, verified.signatures)
