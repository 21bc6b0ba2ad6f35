"""Sign a package: a DSSE envelope over the RFC 8785 manifest of every entry (ARF.md section 6).

Signing reads the package once and writes only what changes, in bounded memory whatever its size:

1. open it, take its write lock (`PackageBusy` if another process holds it), then read it with
   the hardened reader and `verify_layout()` (a hostile package is refused before anything is
   signed), and read the document for its `metadata.id`;
2. stream SHA-256 over every entry (one thread per CPU, up to 8, for a file on disk), CRC-32 checked, and
   build the manifest; or, to countersign, verify the existing envelope and entries fully
   and reuse its payload bytes, so every signature covers one and the same payload;
3. sign `PAE(payloadType, payload)` and add the signature, with the public key as an
   unauthenticated hint (`dsse` module docstring), to the envelope;
4. write the envelope `META-INF/arfsec/signature.dsse.json`, which sorts last (S4):
   - **in place** when the package already is what a signed package must be (canonical
     layout, every entry STORED, no entry after an old envelope): only the tail from the old
     envelope, or from the central directory, is rewritten, under a rollback journal
     (`arfsec.container.inplace`: readers see the old package or the new one, and a crash
     leaves a journal that `arf recover` rolls back). Nothing before the tail is written;
   - otherwise **by copy** through `atomic_write` (temp file, fsync, rename, fsync of the
     directory), in canonical order with the writer's headers and **every entry STORED**:
     STORED entries are copied as they are (`ZipWriter.add_raw`), DEFLATE ones are inflated
     on the way. A DEFLATE stream has bits no content hash covers (the padding of its last
     byte; any re-encoding of the same data), so a signed package stores nothing
     compressed and every byte of the file is pinned by the signature or by the canonical
     layout (S1). `output=` and `rewrite=True` always copy.
   Either way the source must be the same file (device, inode, size, mtime) when the
   envelope is written as before step 2, or nothing is written.

On any error the original file is untouched and no temporary file or journal is left behind.

Example:

    key = Keystore().private_key("alice", passphrase)
    sign_package("avatar.arf", key, name="alice/robot", version="1.0.0")
    sign_package("avatar.arf", registry_key)            # countersignature: keeps alice's
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import errno
import io
import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from arfsec.container import ZipReader, ZipWriter
from arfsec.container.inplace import IN_PLACE_SUPPORTED, MAX_TAIL, locked, replace_tail
from arfsec.container.isobmff.magic import is_isobmff_source
from arfsec.container.received import RangeDigest
from arfsec.container.writer import check_canonical_layout
from arfsec.errors import ContainerNotCanonical, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.security._hashing import FileIdentity, ReaderPool, default_workers, digest_entries
from arfsec.security._package_io import digest_bytes, document_id, read_document, read_envelope
from arfsec.security.dsse import ENVELOPE_PATH, PAYLOAD_TYPE, Envelope, Signature, pae
from arfsec.security.keys import PrivateKey
from arfsec.security.manifest import DOCUMENT_PATH, EntryDigest, Manifest, validate_package_id
from arfsec.security.trust import TrustPolicy
from arfsec.security.verify import verify_reader

__all__ = ["SignResult", "rewrite_package", "sign_package"]

STORED = 0  # zip method: no compression

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SignResult:
    path: Path
    manifest: Manifest
    keyid: str
    signatures: int
    countersigned: bool
    in_place: bool = False  # the envelope was written over the old tail, not by copying the file

    def to_dict(self) -> dict[str, object]:
        m = self.manifest
        return {"path": str(self.path), "keyid": self.keyid, "signatures": self.signatures,
                "countersigned": self.countersigned, "inPlace": self.in_place,
                "package": {"name": m.name, "version": m.version},
                "avatarId": m.avatar_id, "entries": len(m.entries) + 1, "created": m.created}


def sign_package(
    path: str | os.PathLike[str],
    key: PrivateKey,
    *,
    name: str | None = None,
    version: str | None = None,
    output: str | os.PathLike[str] | None = None,
    replace: bool = False,
    rewrite: bool = False,
    now: dt.datetime | None = None,
    limits: Limits = DEFAULT_LIMITS,
    workers: int | None = None,
    received: Mapping[int, RangeDigest] | None = None,
) -> SignResult:
    """Sign `path` (in place, or into `output`) with `key`.

    Args:
        name, version: `owner/avatar` and SemVer; required for a first signature. When
            countersigning they may be omitted, and if given must match the manifest.
        replace: drop existing signatures and sign afresh (after the package changed).
        rewrite: copy the whole package even when the envelope could be written in place
            (for a file that readers outside arfsec may hold open while it is signed).
        now: the manifest's `created` time (default: the current UTC time).
        received: when countersigning, SHA-256 and CRC-32 of byte ranges of this very file that
            the caller computed as it wrote them (`arfsec.container.received.ReceivedScanner`,
            a server hashing an upload as it arrives): an entry whose data is exactly such a
            range is verified against it instead of being read again. The caller vouches that
            the file's bytes in those ranges are still the ones it hashed.

    Raises:
        UsageError: missing name/version, a key that cannot sign, or a key that already signed.
        PackageBusy: another process is signing the package.
        MalformedError: the package is broken or hostile (nothing is signed);
            `InterruptedWrite` when an earlier in-place write left its journal.
        VerificationError: countersigning a package whose existing signature does not verify
            (re-sign with `replace=True` once you have checked why it changed).
    """
    if not key.public_key.can_sign:
        raise UsageError(f"{key.type} keys cannot sign; use an ed25519 or p256 key")
    src = Path(path)
    dst = Path(output) if output is not None else src
    in_place = IN_PLACE_SUPPORTED and not rewrite and (output is None or _same_file(src, dst))
    f = _open_source(src, writable=in_place)
    in_place = in_place and f.writable()
    with f, locked(f, src):  # (locked refuses a journal)
        if is_isobmff_source(f):
            return _sign_isobmff(f, dst, key, name, version, replace, now, limits, workers)
        with ZipReader(f, limits=limits) as reader:
            return _sign_open(reader, src, dst, f, key, name, version, replace, in_place, now, limits, workers,
                              received)


def _sign_isobmff(f: BinaryIO, dst: Path, key: PrivateKey, name: str | None, version: str | None, replace: bool,
                  now: dt.datetime | None, limits: Limits, workers: int | None) -> SignResult:
    """The ISOBMFF form (format decisions I13, I14): its zip form is rebuilt beside `dst`, signed
    there as any zip package, and converted back over `dst`, so the envelope is an item and the
    signature covers the zip form a verifier rebuilds. The source must be the same file when
    the result is written, or nothing is."""
    from arfsec.container.isobmff.convert import through_zip_form, write_zip_form
    from arfsec.container.isobmff.reader import IsobmffReader

    before = FileIdentity.of(f)
    # the signed file keeps the layout it had (I15)
    with IsobmffReader(f, limits=limits) as r, through_zip_form(dst, fragmented=r.fragmented, limits=limits) as tmp:
        write_zip_form(r, tmp, limits=limits)
        signed = sign_package(tmp, key, name=name, version=version, replace=replace, now=now, limits=limits,
                              workers=workers)
        if FileIdentity.of(f) != before:
            raise UsageError("the package changed while it was being signed; nothing was written")
    logger.info("signed %s (ISOBMFF, through its zip form)", dst)
    return dataclasses.replace(signed, path=dst, in_place=False)


def _sign_open(reader: ZipReader, src: Path, dst: Path, f: BinaryIO, key: PrivateKey, name: str | None,
               version: str | None, replace: bool, in_place: bool, now: dt.datetime | None, limits: Limits,
               workers: int | None, received: Mapping[int, RangeDigest] | None = None) -> SignResult:
    """Steps 1 to 4 of the module docstring on the opened, locked package."""
    before = FileIdentity.of(f)
    reader.verify_layout()
    workers = workers or default_workers()
    existing = ENVELOPE_PATH in reader and not replace
    if existing:
        envelope, manifest = _countersign_base(reader, src, f, key, name, version, limits, workers, received)
    else:
        if name is None or version is None:
            raise UsageError("a first signature needs --name owner/avatar and --version X.Y.Z")
        validate_package_id(name, version)
        manifest = _build_manifest(reader, src, f, name, version, now, limits, workers)
        envelope = Envelope(PAYLOAD_TYPE, manifest.to_bytes(), ())
    signature = Signature(key.keyid, key.sign(pae(envelope.payload_type, envelope.payload)), key.public_key)
    envelope = envelope.with_signature(signature)
    tail = _tail(reader) if in_place else None
    if tail is not None:
        offset, keep = tail
        new_tail = _signed_tail(reader, keep, envelope.to_json(), limits)
        if FileIdentity.of(f) != before:
            raise UsageError("the package changed while it was being signed; nothing was written")
        replace_tail(f, src, offset, new_tail)
    else:
        rewrite_package(reader, dst, {ENVELOPE_PATH: envelope.to_json()}, drop={ENVELOPE_PATH},
                        guard=(f, before), store=True, limits=limits)
    how = "in place" if tail is not None else "by copy"
    logger.info("signed %s (%s) as %s %s with key %s", dst, how, manifest.name, manifest.version, key.keyid)
    return SignResult(dst, manifest, key.keyid, len(envelope.signatures), existing, tail is not None)


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.samefile(b)
    except OSError:
        return False


def _open_source(src: Path, *, writable: bool) -> BinaryIO:
    """The package, read-write when it may be signed in place (read-only if that is refused)."""
    try:
        if writable:
            try:
                # Never through a symbolic link: the copy replaces a link at `src` rather than
                # writing to its target (`atomic_write`), and in place must do no differently.
                fd = os.open(src, os.O_RDWR | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_BINARY", 0))
                return open(fd, "r+b", buffering=0)
            except PermissionError:
                pass  # a read-only file can still be signed by copy (into a writable directory)
            except OSError as e:
                if e.errno != errno.ELOOP:  # ELOOP: `src` is a symbolic link
                    raise
        return open(src, "rb", buffering=0)
    except FileNotFoundError:
        raise UsageError(f"{src} does not exist") from None
    except IsADirectoryError:
        raise UsageError(f"{src} is a directory, not a package") from None


def _tail(reader: ZipReader) -> tuple[int, int] | None:
    """(offset, entries kept) when the envelope can be written over the tail from `offset`:
    the package is already in signed form (canonical, all STORED) and nothing but an old
    envelope follows the signed entries. None means: copy the package."""
    by_offset = sorted(reader.entries, key=lambda e: e.offset)
    if any(e.method != STORED for e in by_offset):
        return None
    try:
        check_canonical_layout(reader)
    except ContainerNotCanonical:
        return None
    keep = len(by_offset)
    offset = reader.central_directory[0]
    if ENVELOPE_PATH in reader:
        if by_offset[-1].name != ENVELOPE_PATH:
            return None  # another arfsec entry sorts after the envelope: the copy drops nothing
        keep -= 1
        offset = by_offset[-1].offset
    if reader.file_size - offset > MAX_TAIL:
        return None
    return offset, keep


def _signed_tail(reader: ZipReader, keep: int, envelope: bytes, limits: Limits) -> bytes:
    """The envelope entry, central directory and end records that follow the kept entries."""
    out = io.BytesIO()
    writer = ZipWriter.continuing(out, reader, keep, limits=limits)
    writer.add(ENVELOPE_PATH, envelope, compress=False)
    writer.close()
    return out.getvalue()


def _build_manifest(reader: ZipReader, path: Path, f: BinaryIO, name: str, version: str, now: dt.datetime | None,
                    limits: Limits, workers: int) -> Manifest:
    names = reader.names()
    if DOCUMENT_PATH not in reader:
        raise UsageError(f"{path} has no {DOCUMENT_PATH}: not an ARF package")
    document = read_document(reader, limits)
    avatar_id = document_id(document, names, limits)
    if not isinstance(avatar_id, str) or not avatar_id:
        raise UsageError("metadata.id must be a non-empty string to sign (a UUID is canonical)")
    others = [n for n in names if n not in (DOCUMENT_PATH, ENVELOPE_PATH)]
    with ReaderPool(reader, f, workers, limits) as pool:
        digests = digest_entries(pool.readers, others)
    doc_digest = digest_bytes(document)
    return Manifest.build(
        name, version, avatar_id, EntryDigest(DOCUMENT_PATH, doc_digest.size, doc_digest.sha256.hex()),
        [EntryDigest(n, digests[n].size, digests[n].sha256.hex()) for n in others], now)


def _countersign_base(reader: ZipReader, path: Path, f: BinaryIO, key: PrivateKey, name: str | None,
                      version: str | None, limits: Limits, workers: int,
                      received: Mapping[int, RangeDigest] | None = None) -> tuple[Envelope, Manifest]:
    """The existing envelope, after verifying it and every entry against it (nobody trusted)."""
    from arfsec.security.dsse import parse_envelope

    # A VerificationError here means the package changed since it was signed: the caller
    # decides (sign with replace=True) after finding out why; nothing is countersigned. A
    # partial package is never countersigned: a signature must cover what it was given.
    manifest = verify_reader(reader, TrustPolicy(), fileobj=f, limits=limits, workers=workers,
                             received=received).manifest
    assert manifest is not None
    if (name is not None and name != manifest.name) or (version is not None and version != manifest.version):
        raise UsageError(f"the package is signed as {manifest.name} {manifest.version}; a countersignature "
                         "covers the same manifest (omit --name/--version, or use --replace)")
    envelope = parse_envelope(read_envelope(reader, limits), limits=limits)
    if any(s.keyid == key.keyid for s in envelope.signatures):
        raise UsageError(f"key {key.keyid} has already signed this package")
    if len(envelope.signatures) >= limits.max_signatures:
        raise UsageError(f"the package already has {len(envelope.signatures)} signatures (the limit)")
    return envelope, manifest


def rewrite_package(
    reader: ZipReader,
    dst: Path,
    replacements: dict[str, bytes],
    *,
    drop: frozenset[str] | set[str] = frozenset(),
    guard: tuple[BinaryIO, FileIdentity] | None = None,
    store: bool = False,
    limits: Limits = DEFAULT_LIMITS,
) -> None:
    """Write `reader`'s entries to `dst` atomically, in canonical order, copying them as stored.

    `replacements` gives new bytes for some names (added if absent); names in `drop` are left
    out unless replaced. With `guard=(file, identity)`, the source must still have `identity`
    once everything is copied, or nothing is written (it changed under us). With `store`,
    every entry is written STORED (DEFLATE entries inflated on the way, CRC-checked), as a
    signed package requires (see the module docstring).

    @private: the copy itself is `arfsec.container.rewrite.write_rewrite`, the one rewrite
    primitive every rewriter uses.
    """
    from arfsec.container.rewrite import write_rewrite

    unchanged = None if guard is None else (lambda: FileIdentity.of(guard[0]) == guard[1])
    write_rewrite(reader, dst, replace_entries=replacements, drop=drop, security="keep", store=store,
                  unchanged=unchanged, limits=limits)
