"""The CENC form of a protected AAU stream (format decision I17): the item's framing, and the
ISO/IEC 23001-7 boxes its track carries in the ISOBMFF form.

The item format (`arfsec-cenc-v1`, whose cryptography is `arfsec.security.cenc`) is defined
here, at the container level, because the converter derives the track's protection boxes from
the item's clear framing alone: no key is needed to write, read or verify the ISOBMFF form,
and the boxes are a function of the zip form (decision I14). The item is an AAU stream whose
CONFIG unit, unit headers and 9-byte sample heads are clear, each sample's remaining bytes
AES-128-CTR ciphertext (one CENC subsample: `CLEAR_BYTES` clear, the rest protected; IV =
the sample's 0-based index, 8 bytes), then one tag unit (type 127, 32 bytes).

The track (decision I17): sample entry `encm` holding the `arfC` box and `sinf` (`frma`
`arfa`, `schm` `cenc` 1.0, `schi`/`tenc` v0: protected, 8-byte IVs, the kid as default_KID);
`senc` (v0, flag 2: per sample its IV and one subsample) with `saiz` (default size 16) and
`saio` (one entry, the first record of `senc`) as the last boxes of `stbl` (plain layout,
absolute offset) or of each `traf` (fragmented, offset from `tfhd`'s base data offset).

Reading (`parse_protection`), in order, each error naming the box and offset: `sinf` with
`frma` `arfa`, `schm` `cenc` (another scheme, `cbcs` included, is `UnsupportedBox`) and `tenc`
(8- or 16-byte IVs, protected, a 16-byte kid); then per sample table or fragment `senc`,
`saiz` and `saio` present once; sample counts equal to the track's before anything is
allocated; every subsample count at least 1 and bounded by its box; each sample's clear and
protected bytes summing to its size; `saiz` agreeing with the records; `saio` pointing at
`senc`'s first record.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

from arfsec.container.isobmff.boxes import Box, BoxCounter, ReadAt, box, full_box, iter_children, read_full_header
from arfsec.errors import IsobmffError, LimitExceeded, ProtectedItemMalformed, UnsupportedBox
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = ["CLEAR_BYTES", "ENCRYPTED_ENTRY", "IV_SIZE", "SCHEME", "TAG_SIZE", "TAG_TYPE", "TAG_UNIT_SIZE",
           "CencLayout", "TrackProtection", "cenc_layout", "parse_protection", "parse_sinf", "patch_saio",
           "protection_boxes", "sinf", "walk_samples"]

#: The `data[].protection` scheme whose items take this form.
SCHEME = "arfsec-cenc-v1"
#: Clear bytes at the start of every sample: the unit header (5) and the sample head (9).
CLEAR_BYTES = 14
IV_SIZE = 8
TAG_TYPE = 127
TAG_SIZE = 32
_HEADER = 5
TAG_UNIT_SIZE = _HEADER + TAG_SIZE
_CONFIG = 0
#: The protected twin of the `arfa` sample entry (14496-12 section 8.12: `encm` for metadata).
ENCRYPTED_ENTRY = "encm"
_SCHEME_TYPE, _SCHEME_VERSION = b"cenc", 0x00010000
_RECORD = IV_SIZE + 2 + 6  # IV, subsample_count, one (clear u16, protected u32)
_UNIT_HEADER = struct.Struct(">BI")


@dataclass(frozen=True, slots=True)
class CencLayout:
    """Where the samples of a protected stream lie: (offset, size) per sample, in order, and the
    offset of its tag unit (which is also the plaintext's length)."""

    samples: list[tuple[int, int]]
    tag_at: int

    @staticmethod
    def iv(index: int) -> bytes:
        return index.to_bytes(IV_SIZE, "big")


@dataclass(frozen=True, slots=True)
class TrackProtection:
    """A CENC track as read: the kid, the IV size and, per sample, its IV and subsamples."""

    kid: bytes
    iv_size: int
    ivs: list[bytes] = field(default_factory=list)
    subsamples: list[tuple[tuple[int, int], ...]] = field(default_factory=list)


def walk_samples(data: bytes | bytearray | memoryview, end: int, *, base: int, size: int, units: int,
                 limits: Limits) -> tuple[list[tuple[int, int]], int, int]:
    """The framing rules of the clear part of an item, over the whole units of `data[:end]`,
    which holds the stream's bytes from offset `base` of its `size` (the whole stream, or one
    window of it): no unit runs past `size`, unit 0 is CONFIG, no later unit is a tag unit or
    shorter than its clear head, at most `Limits.max_aau_units` units (`units` were counted
    before `data`). Returns the samples as (offset in `data`, size), the bytes of whole units
    walked, and the units counted. Errors name stream offsets (`ProtectedItemMalformed`)."""
    samples: list[tuple[int, int]] = []
    append, header, cap = samples.append, _UNIT_HEADER.unpack_from, limits.max_aau_units
    pos = 0
    while end - pos >= _HEADER:
        kind, length = header(data, pos)
        at, n, kind = base + pos, _HEADER + length, kind >> 1
        if at + n > size:
            raise ProtectedItemMalformed(f"{SCHEME}: the unit at byte {at} declares {length} bytes past the end")
        if pos + n > end:
            break  # the rest of this unit is in the next window
        units += 1
        if units > cap:
            raise ProtectedItemMalformed(f"{SCHEME}: more than max_aau_units ({cap}) units")
        if at == 0:
            if kind != _CONFIG:
                raise ProtectedItemMalformed(f"{SCHEME}: the stream does not start with a CONFIG unit")
        elif kind == TAG_TYPE:
            raise ProtectedItemMalformed(f"{SCHEME}: a tag unit at byte {at} before the end")
        elif n < CLEAR_BYTES:
            raise ProtectedItemMalformed(f"{SCHEME}: the unit at byte {at} is shorter than a sample head")
        else:
            append((pos, n))
        pos += n
    return samples, pos, units


def cenc_layout(data: bytes | bytearray | memoryview, *, limits: Limits = DEFAULT_LIMITS) -> CencLayout:
    """The samples and tag of a protected stream after the structural checks (no key involved):
    the item ends with the tag unit of exactly `TAG_UNIT_SIZE` bytes, and before it the framing
    rules of `walk_samples` hold and fill it exactly. Raises `ProtectedItemMalformed`."""
    n = len(data)
    tag = n - TAG_UNIT_SIZE
    if tag < 0 or data[tag] >> 1 != TAG_TYPE or int.from_bytes(data[tag + 1:tag + 5], "big") != TAG_SIZE:
        raise ProtectedItemMalformed(f"{SCHEME}: the item does not end with its {TAG_UNIT_SIZE}-byte tag unit")
    if tag == 0:
        raise ProtectedItemMalformed(f"{SCHEME}: the stream does not start with a CONFIG unit")
    samples, walked, _ = walk_samples(data, tag, base=0, size=tag, units=0, limits=limits)
    if walked < tag:
        raise ProtectedItemMalformed(f"{SCHEME}: a unit header is cut at byte {walked}")
    return CencLayout(samples, tag)


# ------------------------------------------------------------------ writing


def sinf(kid: bytes) -> bytes:
    """The `sinf` of the `encm` sample entry: original format `arfa`, scheme `cenc` 1.0, `tenc`."""
    tenc = full_box("tenc", 0, 0, bytes(2), bytes([1, IV_SIZE]), kid)
    return box("sinf", box("frma", b"arfa"), full_box("schm", 0, 0, _SCHEME_TYPE, struct.pack(">I", _SCHEME_VERSION)),
               box("schi", tenc))


def protection_boxes(first: int, sizes: Sequence[int]) -> tuple[bytes, int]:
    """`saiz`, `saio` (offset 0, to be patched) and `senc` for samples first..first+len-1 of a
    track, and the size of `senc`. They end their container, so its end tells where they lie:
    `saio`'s 8-byte offset field ends `len(senc)` before it, `senc`'s first record begins
    `len(senc) - 16` before it (`patch_saio`)."""
    records = b"".join(CencLayout.iv(first + i) + struct.pack(">HHI", 1, min(CLEAR_BYTES, s), s - min(CLEAR_BYTES, s))
                       for i, s in enumerate(sizes))
    senc = full_box("senc", 0, 0x000002, struct.pack(">I", len(sizes)), records)
    saiz = full_box("saiz", 0, 0, struct.pack(">BI", _RECORD, len(sizes)))
    saio = full_box("saio", 1, 0, struct.pack(">IQ", 1, 0))
    return saiz + saio + senc, len(senc)


def patch_saio(container: bytes, senc_size: int, end: int, base: int) -> bytes:
    """`container` (ending with `protection_boxes`' boxes, its last byte at absolute offset
    `end - 1`) with `saio` pointing at `senc`'s first record, counted from `base`."""
    field_at = len(container) - senc_size - 8
    record = end - senc_size + 16
    return container[:field_at] + struct.pack(">Q", record - base) + container[field_at + 8:]


# ------------------------------------------------------------------ reading


def parse_sinf(read: ReadAt, entry: Box, counter: BoxCounter, depth: int) -> TrackProtection:
    """The `encm` entry's `sinf`: the checks of the module docstring, first part."""
    found = [c for c in iter_children(read, entry.start + 8, entry.end, entry.path, depth, counter) if c.type == "sinf"]
    if len(found) != 1:
        raise IsobmffError(f"{ENCRYPTED_ENTRY} needs exactly one sinf box", box=entry.path, offset=entry.offset)
    kids = {c.type: c for c in iter_children(read, found[0].start, found[0].end, found[0].path, depth + 1, counter)}
    frma, schm, schi = kids.get("frma"), kids.get("schm"), kids.get("schi")
    if frma is None or schm is None or schi is None:
        raise IsobmffError("sinf needs frma, schm and schi", box=found[0].path, offset=found[0].offset)
    if read(frma.start, 4) != b"arfa":
        raise UnsupportedBox("the protected sample entry's original format is not arfa", box=frma.path,
                             offset=frma.offset)
    if schm.payload_size < 12 or read(schm.start + 4, 8) != _SCHEME_TYPE + struct.pack(">I", _SCHEME_VERSION):
        raise UnsupportedBox(f"scheme {read(schm.start + 4, 4)!r}: only cenc 1.0 is read", box=schm.path,
                             offset=schm.offset)
    tenc = next((c for c in iter_children(read, schi.start, schi.end, schi.path, depth + 2, counter)
                 if c.type == "tenc"), None)
    if tenc is None or tenc.payload_size < 24:
        raise IsobmffError("schi needs a tenc box", box=schi.path, offset=schi.offset)
    version, _ = read_full_header(read, tenc)
    protected, iv_size = read(tenc.start + 6, 2)
    if version != 0 or protected != 1 or iv_size not in (8, 16):
        raise UnsupportedBox(f"tenc version {version}, protected {protected}, IV size {iv_size}: a protected "
                             "track with 8- or 16-byte IVs is read", box=tenc.path, offset=tenc.offset)
    return TrackProtection(read(tenc.start + 8, 16), iv_size)


def parse_protection(read: ReadAt, kids: dict[str, Box], parent: Box, sizes: Sequence[int], base: int,
                     protection: TrackProtection, limits: Limits) -> None:
    """Append the IVs and subsamples of `sizes`' samples from `parent`'s (an `stbl` or a `traf`)
    `senc`, `saiz`, `saio` to `protection`, after the checks of the module docstring; `base` is
    what `saio`'s offset counts from (0 in `stbl`, the base data offset in `traf`)."""
    senc, saiz, saio = kids.get("senc"), kids.get("saiz"), kids.get("saio")
    if senc is None or saiz is None or saio is None:
        raise IsobmffError("a protected track needs senc, saiz and saio", box=parent.path, offset=parent.offset)
    count = len(sizes)
    _, flags = read_full_header(read, senc)
    n = int.from_bytes(read(senc.start + 4, 4), "big") if senc.payload_size >= 8 else -1
    if n != count:
        raise IsobmffError(f"senc holds {n} samples, the track {count}", box=senc.path, offset=senc.offset)
    if count > limits.max_aau_units:
        raise LimitExceeded("max_aau_units", count, limits.max_aau_units, where=f"box {senc.path!r}")
    iv_size = protection.iv_size
    if senc.start + 8 + count * (iv_size + (2 if flags & 2 else 0)) > senc.end:
        raise IsobmffError(f"{count} records cannot fit in the box", box=senc.path, offset=senc.offset)
    data = read(senc.start + 8, senc.end - senc.start - 8)
    pos, record_sizes = 0, []
    for i, size in enumerate(sizes):
        start = pos
        if pos + iv_size > len(data):
            raise IsobmffError(f"sample {i}'s record runs past the box", box=senc.path, offset=senc.offset)
        iv = data[pos:pos + iv_size]
        pos += iv_size
        parts: tuple[tuple[int, int], ...] = ((0, size),)
        if flags & 2:
            (k,) = struct.unpack_from(">H", data, pos) if pos + 2 <= len(data) else (0,)
            if k == 0 or pos + 2 + 6 * k > len(data):
                raise IsobmffError(f"sample {i}: {k} subsamples do not fit", box=senc.path, offset=senc.offset)
            parts = tuple(struct.unpack_from(">HI", data, pos + 2 + 6 * j) for j in range(k))
            pos += 2 + 6 * k
            if sum(c + p for c, p in parts) != size:
                raise IsobmffError(f"sample {i}: subsamples cover {sum(c + p for c, p in parts)} of its {size} bytes",
                                   box=senc.path, offset=senc.offset)
        protection.ivs.append(iv)
        protection.subsamples.append(parts)
        record_sizes.append(pos - start)
    if pos != len(data):
        raise IsobmffError("bytes after the last sample's record", box=senc.path, offset=senc.offset)
    default, n_saiz = struct.unpack(">BI", read(saiz.start + 4, 5)) if saiz.payload_size >= 9 else (0, -1)
    listed = list(read(saiz.start + 9, n_saiz)) if default == 0 and 0 <= n_saiz <= saiz.payload_size - 9 else []
    mismatch = any(s != default for s in record_sizes) if default else listed != record_sizes
    if n_saiz != count or mismatch:
        raise IsobmffError("saiz does not match senc's records", box=saiz.path, offset=saiz.offset)
    version, _ = read_full_header(read, saio)
    width = 8 if version == 1 else 4
    entries = int.from_bytes(read(saio.start + 4, 4), "big") if saio.payload_size >= 8 else 0
    fits = entries == 1 and saio.payload_size >= 8 + width
    offset = int.from_bytes(read(saio.start + 8, width), "big") if fits else -1
    if entries != 1 or base + offset != senc.start + 8:
        raise IsobmffError("saio does not point at senc's first record", box=saio.path, offset=saio.offset)
