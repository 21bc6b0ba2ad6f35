"""Verified means used: a package handle whose every read is checked against the signed manifest.

Verifying a package and then opening it again to load it leaves a gap: the second open may
read other bytes (a file renamed over the path, an HTTP server answering the second request
differently, a file object rewritten in between), and a loader that checks only CRC-32 loads
them. `VerifiedPackage.open` closes the gap by making verification and use one operation:

1. the source is opened **once** (a path by one descriptor, never re-opened by name; bytes,
   a file object or `arfsec.client.HttpRangeFile` as given) and wrapped in a
   `VerifyingReader`;
2. the verification steps of `arfsec.security.verify` run on that reader, through the no-I/O
   core (`verify_core`): container, canonical envelope, signatures, canonical manifest,
   entry set (a partial package is accepted and its gaps recorded), central-directory sizes,
   `arf.json` by SHA-256, the avatar binding, trust. With `complete=True` the layout and every
   entry's SHA-256 are checked up front as well (what `arf verify` does);
3. from then on **every read of an entry** (`read`, `open`, `iter_data`, `read_range`,
   `read_range_into`, `iter_raw`) reads the entry's bytes once, checks their size and SHA-256
   against the manifest and only then hands out a byte (`SizeMismatch`, `HashMismatch`). An
   entry up to `IN_MEMORY` bytes is held in memory, a larger one in an anonymous temporary
   file; the last verified entry is kept, so slices of one entry (data items with
   `offset`/`byteLength`, protected-item records) are served from the checked copy, not
   re-read. `arf.json` and the envelope are served from the bytes verification checked.

So loading one LOD through the handle reads each of its entries exactly once (the hash is
computed on that read: no second pass), and remote packages are verified partially by
default: the central directory, `arf.json`, the envelope, and the entries actually used.
`Avatar.load`, `Animator`, `open_protected_item` and `safe_extract` take the handle as they
take a `Package`, because it is one.

Example:

    with VerifiedPackage.open("avatar.arf", policy=TrustPolicy([alice])) as vp:
        print(vp.trust.trusted_signers, vp.envelope_sha256, vp.missing)
        avatar = Avatar.load(vp, lod="low_quality")        # every byte checked as it is read
"""

from __future__ import annotations

import hashlib
import io
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from arfsec.container import ZipReader
from arfsec.container.isobmff.magic import is_isobmff_source
from arfsec.container.writer import check_canonical_layout
from arfsec.errors import EntryNotFound, NotSigned, SizeMismatch, UnsupportedEntry, UntrustedSigner, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.model import Mode, parse_document
from arfsec.package import Package
from arfsec.security._hashing import Digest, ReaderPool, default_workers, digest_entries
from arfsec.security._package_io import read_document, read_envelope
from arfsec.security.dsse import ENVELOPE_PATH
from arfsec.security.manifest import DOCUMENT_PATH, Manifest
from arfsec.security.trust import TrustPolicy
from arfsec.security.verify import Source
from arfsec.security.verify_core import SignatureCheck, TrustDecision, VerificationCore

__all__ = ["IN_MEMORY", "VerifiedPackage", "VerifyingReader", "open_verified"]

#: Entries up to this size are verified in memory; larger ones are spooled to an anonymous
#: temporary file while hashed, so memory stays bounded (PERF.md section 1: one copy).
IN_MEMORY = 64 << 20
_CHUNK = 1 << 20


class _Copy:
    """One entry's verified bytes: in memory, or in an anonymous temporary file."""

    def __init__(self, name: str, data: bytes | None, spool: BinaryIO | None, size: int) -> None:
        self.name, self.data, self.spool, self.size = name, data, spool, size

    def range(self, start: int, end: int) -> bytes:
        if self.data is not None:
            return self.data[start:end]
        assert self.spool is not None
        self.spool.seek(start)
        return self.spool.read(end - start)

    def into(self, start: int, view: memoryview) -> None:
        if self.data is not None:
            view[:] = self.data[start : start + len(view)]
            return
        assert self.spool is not None
        self.spool.seek(start)
        got = self.spool.readinto(view)  # type: ignore[attr-defined]
        if got != len(view):  # pragma: no cover (our own temporary file)
            raise OSError("short read from the verified copy")

    def chunks(self) -> Iterator[bytes]:
        if self.data is not None:
            view = memoryview(self.data)
            for i in range(0, len(view), _CHUNK):
                yield bytes(view[i : i + _CHUNK])
            return
        assert self.spool is not None
        self.spool.seek(0)
        while chunk := self.spool.read(_CHUNK):
            yield chunk

    def close(self) -> None:
        if self.spool is not None:
            self.spool.close()


class VerifyingReader(ZipReader):
    """A `ZipReader` whose entry reads, once bound to a verified manifest, are checked first.

    Before `bind`, it is the plain hardened reader (verification reads the envelope and the
    document through it). After, every public read method returns only bytes whose size and
    SHA-256 are the manifest's; `entry_reads` counts how often each entry was read from the
    source (each LOD entry once when an avatar is loaded).
    """

    def __init__(self, source: Source, *, limits: Limits = DEFAULT_LIMITS) -> None:
        super().__init__(source, limits=limits)
        self._core: VerificationCore | None = None
        self._pinned: dict[str, bytes] = {}
        self._last: _Copy | None = None
        self.entry_reads: dict[str, int] = {}

    def bind(self, core: VerificationCore, pinned: dict[str, bytes]) -> None:
        """From now on, check every read against `core`'s manifest; `pinned` holds entries
        already verified (the envelope, `arf.json`), served as they are."""
        self._core = core
        self._pinned = dict(pinned)

    @property
    def bound(self) -> bool:
        return self._core is not None

    # -- the check -------------------------------------------------------------------------

    def _verified(self, name: str, *, keep: bool = True) -> _Copy:
        if self._core is None:
            raise UsageError("VerifyingReader used before verification bound it to a manifest")
        if name in self._pinned:
            data = self._pinned[name]
            return _Copy(name, data, None, len(data))
        if self._last is not None and self._last.name == name:
            return self._last
        expected = self._core.expected(name)
        info = self.info(name)
        if info.size != expected.size:
            raise SizeMismatch("entry size differs from the signed manifest", entry=name,
                               expected=expected.size, actual=info.size)
        self.entry_reads[name] = self.entry_reads.get(name, 0) + 1
        h = hashlib.sha256()
        size = 0
        if expected.size <= IN_MEMORY:
            data = ZipReader.read(self, name)  # header and CRC-32 checked by the base reader
            h.update(data)
            size = len(data)
            self._core.check_entry(name, Digest(size, h.digest()))
            copy = _Copy(name, data, None, size)
        else:
            spool: BinaryIO = tempfile.TemporaryFile()  # noqa: SIM115 (owned by the copy)
            try:
                for chunk in ZipReader.iter_data(self, name):
                    h.update(chunk)
                    size += len(chunk)
                    spool.write(chunk)
                self._core.check_entry(name, Digest(size, h.digest()))
            except BaseException:
                spool.close()
                raise
            copy = _Copy(name, None, spool, size)
        if keep:
            if self._last is not None:
                self._last.close()
            self._last = copy
        return copy

    # -- every way to read an entry goes through the check ----------------------------------

    def read(self, name: str) -> bytes:
        if not self.bound:
            return super().read(name)
        copy = self._verified(name)
        return copy.data if copy.data is not None else copy.range(0, copy.size)

    def open(self, name: str) -> BinaryIO:
        if not self.bound:
            return super().open(name)
        copy = self._verified(name)
        if copy.data is not None:
            return io.BytesIO(copy.data)
        assert copy.spool is not None
        # A caller may close what it was given: hand out a copy of the checked spool file.
        out: BinaryIO = tempfile.TemporaryFile()  # noqa: SIM115 (the caller closes it)
        for chunk in copy.chunks():
            out.write(chunk)
        out.seek(0)
        return out

    def iter_data(self, name: str) -> Iterator[bytes]:
        if not self.bound:
            return super().iter_data(name)
        return self._verified(name).chunks()

    def iter_data_into(self, name: str, buffer: bytearray) -> Iterator[bytes | memoryview]:
        if not self.bound:
            return super().iter_data_into(name, buffer)
        return iter(self._verified(name).chunks())

    def iter_raw(self, name: str) -> Iterator[bytes]:
        if not self.bound:
            return super().iter_raw(name)
        info = self.info(name)
        if not info.is_stored:  # a verified package stores every entry (check_all_stored)
            raise UnsupportedEntry("a verified package stores every entry", entry=name, offset=info.offset)
        return self._verified(name).chunks()

    def read_range(self, name: str, start: int, end: int) -> bytes:
        if not self.bound:
            return super().read_range(name, start, end)
        size = self.info(name).size
        if not 0 <= start <= end <= size:
            raise ValueError(f"range [{start}, {end}) is not inside 0..{size} of {name!r}")
        return self._verified(name).range(start, end)

    def read_range_into(self, name: str, start: int, buf: bytearray | memoryview) -> None:
        if not self.bound:
            return super().read_range_into(name, start, buf)
        mv = memoryview(buf).cast("B")
        size = self.info(name).size
        if not 0 <= start <= start + len(mv) <= size:
            raise ValueError(f"range [{start}, {start + len(mv)}) is not inside 0..{size} of {name!r}")
        self._verified(name).into(start, mv)
        return None

    def close(self) -> None:
        if self._last is not None:
            self._last.close()
            self._last = None
        super().close()


@dataclass
class VerifiedPackage(Package):
    """A `Package` opened through verification: what was verified, and a reader that checks
    every later read against it (see the module docstring for the promise)."""

    manifest: Manifest
    signatures: tuple[SignatureCheck, ...]
    trust: TrustDecision
    #: SHA-256 (hex) of the envelope entry's bytes (a registry's TUF target custom field pins it).
    envelope_sha256: str
    #: Signed entries this package does not hold (a partial package); empty when complete.
    missing: tuple[str, ...]
    #: Every held entry was hashed at open (`complete=True`), not only as it is read.
    checked_up_front: bool
    _own_file: BinaryIO | None = None

    @property
    def signers(self) -> list[str]:
        """Key ids of every valid signature (trusted or not)."""
        return [s.keyid for s in self.signatures if s.status == "valid"]

    @property
    def trusted(self) -> bool:
        return self.trust.trusted

    @property
    def partial(self) -> bool:
        return bool(self.missing)

    @property
    def verifying_reader(self) -> VerifyingReader:
        assert isinstance(self.reader, VerifyingReader)
        return self.reader

    @classmethod
    def open(cls, source: Source, *, mode: Mode = "lenient", limits: Limits = DEFAULT_LIMITS,
             policy: TrustPolicy | None = None, complete: bool = False, require_trusted: bool = True,
             workers: int | None = None) -> VerifiedPackage:
        """Verify `source` and return the handle; see the module docstring for the steps.

        Args:
            policy: the trusted keys and threshold (required: this is the trusted path).
            complete: refuse a partial package, check the layout and hash every entry now.
            require_trusted: raise `UntrustedSigner` unless the threshold is met (default);
                False returns a handle whose `trust.trusted` is False (for reports).

        Raises:
            UsageError: no policy, or a path that cannot be opened.
            MalformedError, VerificationError: as `verify_package`.
        """
        if policy is None:
            raise UsageError("a verified package needs a trust policy (--trust KEY or a trust store)")
        own: BinaryIO | None = None
        if isinstance(source, str | os.PathLike):
            own = _open_once(Path(source))
            source = own
        if is_isobmff_source(source):  # the zip form is what was signed (format decision I14)
            from arfsec.container.isobmff.convert import rebuild_zip

            try:
                rebuilt = rebuild_zip(source, limits=limits)
            finally:
                if own is not None:
                    own.close()
            own = source = rebuilt
        try:
            reader = VerifyingReader(source, limits=limits)
        except BaseException:
            if own is not None:
                own.close()
            raise
        try:
            return cls._verify(reader, own, mode, limits, policy, complete, require_trusted, workers)
        except BaseException:
            reader.close()
            if own is not None:
                own.close()
            raise

    @classmethod
    def _verify(cls, reader: VerifyingReader, own: BinaryIO | None, mode: Mode, limits: Limits,
                policy: TrustPolicy, complete: bool, require_trusted: bool, workers: int | None) -> VerifiedPackage:
        core = VerificationCore(policy, limits)
        if complete:
            reader.verify_layout()
        if ENVELOPE_PATH not in reader:
            raise NotSigned(f"the package has no signature ({ENVELOPE_PATH})")
        if complete:
            check_canonical_layout(reader)
        core.check_container(reader.entries)
        envelope_raw = read_envelope(reader, limits)
        verified = core.load_envelope(envelope_raw)
        names = reader.names()
        missing = core.check_entry_set(names, {n: reader.info(n).size for n in names}, complete=complete)
        document_raw = read_document(reader, limits)
        core.check_document(document_raw)
        if complete:
            present = [e.path for e in verified.manifest.entries if e.path in reader]
            with ReaderPool(reader, own, workers or default_workers(), limits) as pool:
                digests = digest_entries(pool.readers, present)
            for name in present:
                core.check_entry(name, digests[name])
        trust = core.decide_trust()
        if require_trusted and not trust.trusted:
            have = len(trust.trusted_signers)
            raise UntrustedSigner(f"signatures are valid, but {have} of the required {trust.threshold} come from "
                                  "trusted keys", trusted=have, threshold=trust.threshold)
        reader.bind(core, {ENVELOPE_PATH: envelope_raw, DOCUMENT_PATH: document_raw})
        # The document may name the entries a partial package left out: they are signed.
        parsed = parse_document(document_raw, mode=mode, entry_names=set(names) | set(missing), limits=limits)
        return cls(reader, parsed.document, document_raw, parsed.warnings, mode, verified.manifest,
                   verified.signatures, trust, verified.envelope_sha256, missing, complete, own)

    def read_entry(self, name: str) -> bytes:
        if name in self.missing:
            raise EntryNotFound("a partial package: the signed entry is not in this copy", entry=name)
        return self.reader.read(name)

    def close(self) -> None:
        super().close()
        if self._own_file is not None:
            self._own_file.close()
            self._own_file = None


def _open_once(path: Path) -> BinaryIO:
    try:
        return open(path, "rb", buffering=0)
    except FileNotFoundError:
        raise UsageError(f"{path} does not exist") from None
    except IsADirectoryError:
        raise UsageError(f"{path} is a directory, not a package") from None
    except OSError as e:
        raise UsageError(f"cannot open {path}: {e.strerror}") from None


def open_verified(source: Source, *, policy: TrustPolicy, complete: bool = False, mode: Mode = "lenient",
                  limits: Limits = DEFAULT_LIMITS, require_trusted: bool = True) -> VerifiedPackage:
    """`VerifiedPackage.open`: the one way to use a package when a trust policy is given."""
    return VerifiedPackage.open(source, policy=policy, complete=complete, mode=mode, limits=limits,
                                require_trusted=require_trusted)
