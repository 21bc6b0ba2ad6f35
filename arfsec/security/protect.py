"""`arfsec-aes256gcm-stream-v1`: segmented AEAD for protected data items (ARF.md section 5).

ISO/IEC 21320-1 forbids zip encryption, so a protected item's bytes are replaced, inside
its ordinary entry, by this layout (integers big-endian):

    header  "ARFSEC1\\0" | uint32 seg_size | 8-byte nonce prefix | uint64 plaintext length
    record i = AES-256-GCM(plaintext[i*seg : (i+1)*seg]) || tag, at 28 + i*(seg + 16)
    nonce(i) = prefix || uint32(i)
    aad(i)   = header || "arfsec-seg-v1\\0" || avatarId \\0 || uri \\0 || kid || uint32(i) || uint8(final)

This is the STREAM construction: the index is in the nonce and the AAD, the last record is
flagged, and avatar id, item uri and kid are bound, so records cannot be reordered, dropped,
truncated or moved between items or avatars. The total size must be exactly
`28 + length + 16 n`: a truncated or extended item is refused before any decryption.
Random access needs only the records that cover the requested bytes.

The content key must be 32 bytes (AES-256: `AESGCM` itself would accept 16 and run
AES-128). Structural problems are `ProtectedItemMalformed` (in `arfsec.errors`), found before
any decryption; every authentication failure is the one `DecryptionError`, naming the
record but not the cause. Package-level use is in `protected_read` (reading items),
`package_protect` / `package_unprotect` (rewrites), `protect_select` (selectors) and
`contentkeys` (keys).

```python
key, kid = os.urandom(32), os.urandom(16)
ct = encrypt_bytes(b"mesh bytes", key, avatar_id="av", uri="meshes/body.glb", kid=kid)
assert decrypt_bytes(ct, key, avatar_id="av", uri="meshes/body.glb", kid=kid) == b"mesh bytes"
```
"""

from __future__ import annotations

import os
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import BinaryIO

from cryptography.exceptions import InvalidTag
from cryptography.hazmat.primitives.ciphers.aead import AESGCM

from arfsec.errors import DecryptionError, ProtectedItemMalformed

__all__ = [
    "DEFAULT_SEGMENT",
    "HEADER_SIZE",
    "KEY_SIZE",
    "MAGIC",
    "MAX_RECORDS",
    "SCHEME",
    "TAG_SIZE",
    "ProtectedItemMalformed",
    "SegmentHeader",
    "decrypt_bytes",
    "decrypt_range",
    "decrypt_stream",
    "decrypt_to",
    "encrypt_bytes",
    "encrypt_stream",
    "parse_header",
    "protected_size",
    "wipe",
]

SCHEME = "arfsec-aes256gcm-stream-v1"
MAGIC = b"ARFSEC1\x00"
_HEADER = struct.Struct(">8sI8sQ")
HEADER_SIZE = _HEADER.size  # 28
TAG_SIZE = 16
MIN_SEGMENT = 4096
MAX_SEGMENT = 16 * 1024 * 1024
DEFAULT_SEGMENT = 65536
KEY_SIZE = 32  # AES-256; AESGCM would silently accept a 16-byte key and run AES-128
PREFIX_SIZE = 8
MAX_RECORDS = 1 << 32  # the record index is a uint32 in the nonce and the AAD
_AAD_LABEL = b"arfsec-seg-v1\x00"
_INDEX = struct.Struct(">I")
_INDEX_FINAL = struct.Struct(">IB")

ReadAt = Callable[[int, int], "bytes | memoryview"]  # (offset, size) -> exactly those bytes of the item


@dataclass(frozen=True)
class SegmentHeader:
    raw: bytes
    seg_size: int
    prefix: bytes
    length: int

    @property
    def records(self) -> int:
        return max(1, -(-self.length // self.seg_size))

    @property
    def total_size(self) -> int:
        return HEADER_SIZE + self.length + TAG_SIZE * self.records

    def record_span(self, i: int) -> tuple[int, int]:
        """(offset, size) of record i inside the protected item."""
        start = HEADER_SIZE + i * (self.seg_size + TAG_SIZE)
        plain = min(self.seg_size, self.length - i * self.seg_size) if self.length else 0
        return start, plain + TAG_SIZE


def protected_size(length: int, seg_size: int = DEFAULT_SEGMENT) -> int:
    return HEADER_SIZE + length + TAG_SIZE * max(1, -(-length // seg_size))


def _check_context(key: bytes, avatar_id: str, uri: str, kid: bytes) -> None:
    if len(key) != KEY_SIZE:
        raise ValueError(f"content key must be {KEY_SIZE} bytes (AES-256), not {len(key)}")
    if len(kid) != 16:
        raise ValueError("kid must be 16 raw bytes")
    if "\x00" in avatar_id or "\x00" in uri:
        raise ValueError("avatar id and uri must not contain NUL (they are NUL-separated in the AAD)")


def _aad_prefix(header: bytes, avatar_id: str, uri: str, kid: bytes) -> bytes:
    """The part of aad(i) that is the same for every record (computed once per item)."""
    return b"".join((header, _AAD_LABEL, avatar_id.encode(), b"\x00", uri.encode(), b"\x00", kid))


def parse_header(data: bytes | bytearray | memoryview, total_size: int | None = None) -> SegmentHeader:
    """Parse and check the 28-byte header; with `total_size`, also the exact item size."""
    if len(data) < HEADER_SIZE:
        raise ProtectedItemMalformed(f"protected item has {len(data)} bytes, fewer than its {HEADER_SIZE}-byte header")
    magic, seg, prefix, length = _HEADER.unpack_from(data, 0)
    if magic != MAGIC:
        raise ProtectedItemMalformed(f"not an {SCHEME} item (magic {magic!r} at byte offset 0)")
    if not MIN_SEGMENT <= seg <= MAX_SEGMENT:
        raise ProtectedItemMalformed(f"segment size {seg} at byte offset 8 is outside {MIN_SEGMENT}..{MAX_SEGMENT}")
    h = SegmentHeader(bytes(data[:HEADER_SIZE]), seg, prefix, length)
    if h.records > MAX_RECORDS:
        raise ProtectedItemMalformed(f"length {length} at byte offset 20 needs {h.records} records of {seg} bytes; "
                                     f"the record index allows at most {MAX_RECORDS}")
    if total_size is not None and total_size != h.total_size:
        raise ProtectedItemMalformed(
            f"protected item is {total_size} bytes; its header (length {length}, segment {seg}) needs exactly "
            f"{h.total_size}: truncated, extended or not this scheme")
    return h


# --- encryption --------------------------------------------------------------------------------


def _chunks(source: BinaryIO, size: int) -> Iterator[bytes]:
    while True:
        chunk = source.read(size)
        while chunk and len(chunk) < size:  # file objects may return short reads
            more = source.read(size - len(chunk))
            if not more:
                break
            chunk += more
        if not chunk:
            return
        yield chunk


def encrypt_stream(
    source: BinaryIO,
    length: int,
    out: BinaryIO,
    key: bytes,
    *,
    avatar_id: str,
    uri: str,
    kid: bytes,
    seg_size: int = DEFAULT_SEGMENT,
    prefix: bytes | None = None,
) -> int:
    """Encrypt `length` bytes from `source` into `out` in bounded memory; returns bytes written.

    `prefix` is for tests only: a fresh random prefix per item and per protection is what
    keeps (key, nonce) pairs unique.
    """
    _check_context(key, avatar_id, uri, kid)
    if not MIN_SEGMENT <= seg_size <= MAX_SEGMENT:
        raise ValueError(f"segment size must be {MIN_SEGMENT}..{MAX_SEGMENT}")
    if length < 0:
        raise ValueError("length must not be negative")
    n = max(1, -(-length // seg_size))
    if n > MAX_RECORDS:
        raise ValueError(f"{length} bytes need {n} records of {seg_size}; at most {MAX_RECORDS} fit the index")
    prefix = os.urandom(PREFIX_SIZE) if prefix is None else prefix
    if len(prefix) != PREFIX_SIZE:
        raise ValueError(f"nonce prefix must be {PREFIX_SIZE} bytes")
    header = _HEADER.pack(MAGIC, seg_size, prefix, length)
    aad0 = _aad_prefix(header, avatar_id, uri, kid)
    aead = AESGCM(key)
    out.write(header)
    written = HEADER_SIZE
    seen = 0
    chunks = _chunks(source, seg_size)
    for i in range(n):
        chunk = next(chunks, b"")
        seen += len(chunk)
        expected = min(seg_size, length - i * seg_size) if length else 0
        if len(chunk) < expected:
            raise ValueError(f"source ended after {seen} of {length} bytes")
        if len(chunk) > expected:
            raise ValueError(f"source holds more than the declared {length} bytes")
        record = aead.encrypt(prefix + _INDEX.pack(i), chunk, aad0 + _INDEX_FINAL.pack(i, i == n - 1))
        out.write(record)
        written += len(record)
    if source.read(1):
        raise ValueError(f"source holds more than the declared {length} bytes")
    return written


def encrypt_bytes(data: bytes, key: bytes, *, avatar_id: str, uri: str, kid: bytes,
                  seg_size: int = DEFAULT_SEGMENT, prefix: bytes | None = None) -> bytes:
    import io

    out = io.BytesIO()
    encrypt_stream(io.BytesIO(data), len(data), out, key, avatar_id=avatar_id, uri=uri, kid=kid,
                   seg_size=seg_size, prefix=prefix)
    return out.getvalue()


# --- decryption --------------------------------------------------------------------------------
#
# One record loop (`_Records.decrypt`) serves every consumer: `decrypt_stream` (the whole item
# into a caller-owned buffer: `ProtectedItemReader.read_all`, `open_protected_item`, `KeyRing`,
# `Avatar.load`), `decrypt_to` (batches into one reused buffer handed to a writer: `unprotect`,
# streaming into the new container entry) and `decrypt_range` (random access).


def _fail(i: int) -> DecryptionError:
    return DecryptionError(f"segment {i} fails authentication (wrong key, wrong item or avatar, reordered, "
                           "swapped or tampered)", segment=i)


def wipe(buf: bytearray | memoryview) -> None:
    """Overwrite a plaintext buffer in place, a chunk at a time (no buffer of its size is made).

    Best effort: copies made elsewhere (by callers, or inside OpenSSL) are out of reach.
    """
    view = memoryview(buf).cast("B")
    zeros = bytes(min(len(view), _WIPE_CHUNK))
    for at in range(0, len(view), _WIPE_CHUNK):
        n = min(_WIPE_CHUNK, len(view) - at)
        view[at : at + n] = zeros if n == len(zeros) else zeros[:n]


_WIPE_CHUNK = 1 << 20


class _Records:
    """The parsed header and AEAD context of one item: decrypts runs of records with one read."""

    __slots__ = ("aad0", "aead", "h", "read_at")

    def __init__(self, read_at: ReadAt, total_size: int, key: bytes, avatar_id: str, uri: str, kid: bytes) -> None:
        _check_context(key, avatar_id, uri, kid)
        self.read_at = read_at
        self.h = parse_header(read_at(0, HEADER_SIZE), total_size)
        self.aead = AESGCM(key)
        self.aad0 = _aad_prefix(self.h.raw, avatar_id, uri, kid)

    def plain_span(self, first: int, last: int) -> int:
        """Plaintext bytes of records [first, last)."""
        h = self.h
        return min(h.length, last * h.seg_size) - first * h.seg_size

    def per_read(self, batch: int) -> int:
        return max(1, batch // (self.h.seg_size + TAG_SIZE))

    def decrypt(self, first: int, last: int, dest: memoryview) -> None:
        """Records [first, last) into `dest` (exactly their plaintext), fetched in one read.

        Per record: one `decrypt_into` straight into `dest` and two short byte joins, which
        keeps the loop near raw AES-GCM speed. Raises `DecryptionError` naming the record.
        """
        h, aead, aad0 = self.h, self.aead, self.aad0
        n, seg, prefix = h.records, h.seg_size, h.prefix
        off = HEADER_SIZE + first * (seg + TAG_SIZE)
        want = self.plain_span(first, last) + (last - first) * TAG_SIZE
        blob = memoryview(self.read_at(off, want))
        if len(blob) != want:
            raise ProtectedItemMalformed(f"records {first}..{last - 1} at byte offset {off} are short "
                                         f"({len(blob)} of {want} bytes)")
        pos = at = 0
        for i in range(first, last):
            plain = min(seg, h.length - i * seg)
            try:
                aead.decrypt_into(prefix + _INDEX.pack(i), blob[pos : pos + plain + TAG_SIZE],
                                  aad0 + _INDEX_FINAL.pack(i, i == n - 1), dest[at : at + plain])
            except InvalidTag:
                raise _fail(i) from None
            pos += plain + TAG_SIZE
            at += plain


def decrypt_stream(
    read_at: ReadAt,
    total_size: int,
    key: bytes,
    *,
    avatar_id: str,
    uri: str,
    kid: bytes,
    out: bytearray | memoryview | None = None,
    batch: int = 1 << 20,
) -> memoryview:
    """Decrypt the whole item into `out` (caller-owned, reused across calls when given).

    Nothing is returned unless every record authenticates; on failure `out` is wiped.
    Records are fetched `batch` bytes at a time (whole records, at least one), so a file
    behind `read_at` sees few large reads, and each is decrypted straight into its place in
    `out`: no other buffer of the item's size is made.
    """
    rec = _Records(read_at, total_size, key, avatar_id, uri, kid)
    h = rec.h
    buf = memoryview(bytearray(h.length) if out is None else out).cast("B")
    if len(buf) < h.length:
        raise ValueError(f"output buffer holds {len(buf)} bytes; the item needs {h.length}")
    n, seg, per_read = h.records, h.seg_size, rec.per_read(batch)
    try:
        for first in range(0, n, per_read):
            last = min(n, first + per_read)
            rec.decrypt(first, last, buf[first * seg : first * seg + rec.plain_span(first, last)])
    except BaseException:
        wipe(buf[: h.length])  # never leave partial plaintext behind
        raise
    return buf[: h.length]


def decrypt_to(
    read_at: ReadAt,
    total_size: int,
    key: bytes,
    write: Callable[[memoryview], object],
    *,
    avatar_id: str,
    uri: str,
    kid: bytes,
    batch: int = 1 << 20,
) -> int:
    """Decrypt the whole item a batch of records at a time into one reused buffer, handing each
    batch to `write` (it must use or copy the bytes before it returns); returns the length.

    Memory is one batch however large the item. Every byte handed over has authenticated, but
    a later record can still fail (`DecryptionError`): the writer must then discard what it
    got, as an atomic write does. The buffer is wiped in place at the end, success or not.
    """
    rec = _Records(read_at, total_size, key, avatar_id, uri, kid)
    h = rec.h
    n, seg, per_read = h.records, h.seg_size, rec.per_read(batch)
    scratch = bytearray(min(h.length, per_read * seg))
    view = memoryview(scratch)
    try:
        for first in range(0, n, per_read):
            last = min(n, first + per_read)
            dest = view[: rec.plain_span(first, last)]
            rec.decrypt(first, last, dest)
            write(dest)
    finally:
        wipe(view)
        view.release()
    return h.length


def decrypt_bytes(data: bytes, key: bytes, *, avatar_id: str, uri: str, kid: bytes) -> bytes:
    mv = memoryview(data)
    return bytes(decrypt_stream(lambda o, s: mv[o : o + s], len(data), key, avatar_id=avatar_id,
                                uri=uri, kid=kid))


def decrypt_range(
    read_at: ReadAt,
    total_size: int,
    key: bytes,
    start: int,
    end: int,
    *,
    avatar_id: str,
    uri: str,
    kid: bytes,
) -> bytes:
    """Plaintext bytes [start, end), reading and decrypting only the records that cover them.

    Each covering record authenticates on its own (index, final flag, header and context in
    its AAD), so the bytes returned are exactly what was encrypted for this item at these
    offsets, although the rest of the item is never read. One read of the header, one of the
    covering records.
    """
    rec = _Records(read_at, total_size, key, avatar_id, uri, kid)
    h = rec.h
    if not 0 <= start <= end <= h.length:
        raise ValueError(f"range [{start}, {end}) is outside the item's {h.length} bytes")
    if start == end:
        return b""
    first, last = start // h.seg_size, (end - 1) // h.seg_size + 1
    base = first * h.seg_size
    plain = bytearray(rec.plain_span(first, last))
    out = memoryview(plain)
    try:
        rec.decrypt(first, last, out)
        return bytes(out[start - base : end - base])
    finally:
        wipe(out)  # the covering plaintext beyond [start, end) is not handed out
        out.release()
