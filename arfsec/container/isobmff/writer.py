"""Deterministic writer of an ARF package as an ISOBMFF file (format decisions I1-I8).

Layout, one input giving one output byte for byte:

    ftyp  major `arf1`, minor 0, compatible `arf1` `isom`
    meta  (FullBox v0)
      hdlr  handler `arfd`, name "ARF avatar"
      pitm  item 1 (the ARF document)
      iloc  v1 (v2 past 65,535 items): 8-byte offsets and lengths, no base offset, no index;
            item 1 by construction method 1 (in `idat`), every other item by method 0 (file
            offset into `mdat`), one extent each, none for an empty item
      iinf  v0 (v1 past 65,535): one `infe` v2 (v3 past 65,535) per item, type `mime`, the
            entry name as item_name, a content type from the extension, an empty
            content_encoding (optional in 14496-12, but mp4box.js and GPAC read it)
      idat  the ARF document bytes as given
    mdat  every other item back to back, in `canonical_order` (largesize past 4 GiB)
    moov  when the package has AAU stream items: one timed-metadata track per stream whose
          samples point into that item's bytes (`track`; decisions I9-I12)
    moof* the fragmented layout (decision I15): the tracks' samples in movie fragments of
          `FRAGMENT_SAMPLES` samples each, still pointing into the items' bytes

`meta` comes before `mdat`, so a reader gets the document and every item's byte range from one
read of the head of the file (progressive download, HTTP Range). Item IDs follow canonical order
from 1. Sizes are measured before anything is written; a file that changes size while being
copied is refused, and the output is written to a temporary file renamed into place.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from arfsec._internal.atomic import atomic_write
from arfsec.container._names import NameIndex, check_name
from arfsec.container.isobmff import _layout as lay
from arfsec.container.isobmff.boxes import box, box_header, full_box
from arfsec.container.isobmff.track import TrackPlan, build_fragments, build_moov
from arfsec.container.writer import canonical_order
from arfsec.errors import LimitExceeded, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = ["ItemSource", "SizedChunks", "build_isobmff", "write_isobmff"]

_CHUNK = 1 << 20
_U16_MAX = 0xFFFF


@dataclass(frozen=True, slots=True)
class SizedChunks:
    """Item bytes known by size and produced on demand (another container's entry)."""

    size: int
    chunks: Callable[[], Iterable[bytes]]


ItemSource = bytes | bytearray | memoryview | os.PathLike[str] | SizedChunks


def _size(src: ItemSource) -> int:
    if isinstance(src, SizedChunks):
        return src.size
    if isinstance(src, os.PathLike):
        return Path(src).stat().st_size
    return len(src)


def _chunks(name: str, src: ItemSource, size: int) -> Iterable[bytes]:
    if isinstance(src, bytes | bytearray | memoryview):
        yield bytes(src)
        return
    got = 0
    if isinstance(src, SizedChunks):
        for chunk in src.chunks():
            got += len(chunk)
            yield chunk
    else:
        with open(src, "rb") as f:
            while chunk := f.read(_CHUNK):
                got += len(chunk)
                yield chunk
    if got != size:
        raise UsageError(f"item {name!r} changed size while being written ({size} then {got} bytes)")


def _iloc(version: int, records: list[tuple[int, int, int, int]]) -> bytes:
    """records: (item_id, construction_method, offset, length); length 0 = no extent."""
    id_fmt = ">I" if version == 2 else ">H"
    parts = [bytes([0x88, 0x00]), struct.pack(id_fmt, len(records))]
    for item_id, method, offset, length in records:
        parts.append(struct.pack(id_fmt, item_id) + struct.pack(">HH", method, 0))
        if length:
            parts.append(struct.pack(">HQQ", 1, offset, length))
        else:
            parts.append(struct.pack(">H", 0))
    return full_box("iloc", version, 0, *parts)


def _iinf(big: bool, names: list[str]) -> bytes:
    infes = []
    for item_id, name in enumerate(names, 1):
        id_field = struct.pack(">I" if big else ">H", item_id)
        infes.append(full_box("infe", 3 if big else 2, 0, id_field, struct.pack(">H", 0),
                              lay.ITEM_TYPE.encode(), name.encode("utf-8") + b"\0",
                              lay.content_type(name).encode() + b"\0", b"\0"))  # empty content_encoding
    count = struct.pack(">I" if big else ">H", len(names))
    return full_box("iinf", 1 if big else 0, 0, count, *infes)


def build_isobmff(out: BinaryIO, entries: Mapping[str, ItemSource], *, limits: Limits = DEFAULT_LIMITS,
                  tracks: Sequence[TrackPlan] = (), fragmented: bool = False,
                  recorded: Sequence[TrackPlan] = ()) -> int:
    """Write the layout above to `out` (needs only `write`); returns the bytes written.

    `tracks` add a `moov` after `mdat` whose samples point into the named stream items; with
    `fragmented`, the sample tables stay empty and movie fragments after `moov` list the
    samples (decision I15). `recorded` (no samples yet, no item) makes the head of a
    recording (decision I18): brand `arfr`, and those tracks after `tracks` in `moov`, whose
    fragments the recorder appends."""
    if recorded and not fragmented:
        raise UsageError("a recording is fragmented: its samples arrive in movie fragments")
    if lay.DOCUMENT_ITEM not in entries:
        raise UsageError(f"an ISOBMFF package needs {lay.DOCUMENT_ITEM} (its primary item)")
    if len(entries) > limits.max_entries:
        raise LimitExceeded("max_entries", len(entries), limits.max_entries)
    names = canonical_order(entries)
    index = NameIndex()
    for name in names:
        if check_name(name, limits):
            raise UsageError(f"{name!r}: directories are not items")
        index.add(name, False)
    sizes = {n: _size(entries[n]) for n in names}
    for name, size in sizes.items():
        if size > limits.max_entry_size:
            raise LimitExceeded("max_entry_size", size, limits.max_entry_size, where=f"item {name!r}")
    total = sum(sizes.values())
    if total > limits.max_total_size:
        raise LimitExceeded("max_total_size", total, limits.max_total_size)
    document = b"".join(_chunks(lay.DOCUMENT_ITEM, entries[lay.DOCUMENT_ITEM], sizes[lay.DOCUMENT_ITEM]))
    big = len(names) > _U16_MAX
    version = 2 if big else 1

    brands = (*lay.COMPATIBLE, lay.RECORDING) if recorded else lay.COMPATIBLE
    ftyp = box("ftyp", lay.BRAND.encode(), struct.pack(">I", 0), *(b.encode() for b in brands))
    hdlr = full_box("hdlr", 0, 0, struct.pack(">I", 0), lay.HANDLER.encode(), bytes(12),
                    lay.HANDLER_NAME.encode() + b"\0")
    pitm = full_box("pitm", 1 if big else 0, 0, struct.pack(">I" if big else ">H", 1))
    iinf = _iinf(big, names)
    idat = box("idat", document)

    def meta_with(records: list[tuple[int, int, int, int]]) -> bytes:
        return full_box("meta", 0, 0, hdlr, pitm, _iloc(version, records), iinf, idat)

    mdat_payload = total - len(document)
    placeholder = [(i, 0, 0, sizes[n]) for i, n in enumerate(names, 1)]
    meta_size = len(meta_with(placeholder))
    mdat_head = box_header("mdat", mdat_payload)
    pos = len(ftyp) + meta_size + len(mdat_head)
    records = [(1, 1, 0, len(document))]
    where: dict[str, int] = {}
    for item_id, name in enumerate(names[1:], 2):
        records.append((item_id, 0, pos, sizes[name]))
        where[name] = pos
        pos += sizes[name]
    missing = [t.item for t in tracks if t.item not in where]
    if missing:
        raise UsageError(f"a track names {missing[0]!r}, which is not an item in mdat")
    meta = meta_with(records)
    assert len(meta) == meta_size  # fixed-width iloc fields: the offsets cannot move the layout
    out.write(ftyp)
    out.write(meta)
    out.write(mdat_head)
    for name in names[1:]:
        for chunk in _chunks(name, entries[name], sizes[name]):
            out.write(chunk)
    if tracks or recorded:
        placed = [(t, where[t.item]) for t in tracks]
        moov = build_moov([*placed, *((r, 0) for r in recorded)], fragmented=fragmented, at=pos)
        out.write(moov)
        pos += len(moov)
        if fragmented:
            fragments = build_fragments(placed, at=pos)
            out.write(fragments)
            pos += len(fragments)
    return pos


def write_isobmff(path: str | os.PathLike[str], entries: Mapping[str, ItemSource], *,
                  limits: Limits = DEFAULT_LIMITS, tracks: Sequence[TrackPlan] = (), fragmented: bool = False) -> None:
    """`build_isobmff` into `path`, atomically: on any error the previous file is untouched."""
    with atomic_write(path, mode=0o644) as out:
        build_isobmff(out, entries, limits=limits, tracks=tracks, fragmented=fragmented)
