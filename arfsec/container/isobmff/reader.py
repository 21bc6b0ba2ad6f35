"""Hardened, lazy reader of the ISOBMFF form of an ARF package (format decisions I1-I8).

It answers the zip reader's questions (`names`, `info`, `read`, `read_range`, `open`), so
`Package` and everything above it read either container. Opening costs the top-level box
headers plus the `meta` box; an item read costs only its extents' bytes, so over an HTTP
Range file a client fetches the head of the file and then one LOD's byte ranges.

At open, in order (every error names the box path and a byte offset):
- `ftyp` is the first box, at offset 0, with whole 4-byte brands, and `arf1` is the major or a
  compatible brand (`IsobmffError`, `UnsupportedBox`);
- top-level boxes lie back to back to the end of the file, each header checked as in `boxes`
  (sizes, `size == 0` only last, depth and box count under `Limits`); containers (`moov`, `moof`,
  `udta`, ...) are walked for the same checks; `ftyp`, `meta` and `moov` at most once
  (`DuplicateBox`); unknown boxes are skipped by size;
- a file-level `meta` exists and is at most `Limits.max_meta_size` before it is read
  (`LimitExceeded`); `meta` v0; in it `hdlr`, `pitm`, `iinf`, `iloc`, `idat`, `dinf`, `iref`,
  `iprp` at most once (`DuplicateBox`); `hdlr`, `pitm`, `iinf`, `iloc` present; the handler is
  `arfd` (`UnsupportedBox`);
- `iinf`: the entry count is at most `Limits.max_entries` and fits the box's size before
  anything is allocated (`LimitExceeded`, `IsobmffError`); exactly that many `infe` children;
  `infe` v2/v3 only, no item protection yet (`UnsupportedBox`); unique item IDs; item names are
  NUL-terminated UTF-8 inside the box and pass the zip reader's name rules (`UnsafePath`,
  `NameCollision`), so every item name is a valid `data[].uri`;
- `iloc`: version 0-2, field sizes 0, 4 or 8, item count bounded and fitting the box as for
  `iinf`; per item: known in `iinf` and listed once, data reference 0 (this file), construction
  method 0 (file offset) or 1 (`idat`); method 2 (item offset, the only way extents can loop
  through other items) is refused (`UnsupportedBox`); at most `Limits.max_item_extents` extents,
  none of length 0 ("to the end", ambiguous: `UnsupportedBox`); every extent lies inside one
  `mdat` payload (method 0) or the `idat` payload (method 1), never in `meta` or past the file
  (`ExtentOutOfBounds`); item sizes within `max_entry_size` and their sum within
  `max_total_size` (`LimitExceeded`);
- every `infe` item has a location, and no two extents of any items share a byte
  (`OverlappingExtents`: one byte read as two items is the zip overlap bomb's twin);
- `pitm` names an item, and that item is `arf.json` (`IsobmffError`);
- a recording (compatible brand `arfr`, decision I18) has its tracks read now, and each track
  with no item of its own is the entry its handler names: a safe name `animations/NAME.aau`
  colliding with no item, within `max_entry_size` and `max_total_size`, and sharing no byte with
  another entry (`OverlappingExtents`).

On first use of `tracks`: the sample tables of `moov`, then the movie fragments after it
(`moof`, the fragmented layout: `track.parse_moov`'s checks; a `moof` before `moov` is refused
at open).

At read: each extent is read with exact-length reads; a file that shrank since open is a
`ContainerError`.
"""

from __future__ import annotations

import io
import itertools
import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import BinaryIO

from arfsec.container._names import NameIndex, check_name, decode_name
from arfsec.container.isobmff import _layout as lay
from arfsec.container.isobmff.boxes import (
    Box,
    BoxCounter,
    ReadAt,
    iter_children,
    read_full_header,
    read_header,
    walk,
)
from arfsec.container.isobmff.magic import is_isobmff
from arfsec.container.isobmff.track import TrackInfo, parse_moov
from arfsec.container.reader import EntryInfo, read_exactly
from arfsec.errors import (
    DuplicateBox,
    EntryNotFound,
    ExtentOutOfBounds,
    IsobmffError,
    LimitExceeded,
    OverlappingExtents,
    StrayBytes,
    UnsupportedBox,
)
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = ["IsobmffReader", "ItemInfo", "is_isobmff"]

Source = str | os.PathLike[str] | bytes | bytearray | memoryview | BinaryIO

_CHUNK = 1 << 20
_TOP_SINGLETONS = frozenset({"ftyp", "meta", "moov"})
_META_SINGLETONS = frozenset({"hdlr", "pitm", "iinf", "iloc", "idat", "dinf", "iref", "iprp"})
_INFE_MIN = 12 + 2 + 2 + 4 + 1  # v2 header, id, protection index, type, empty name


@dataclass(frozen=True, slots=True)
class ItemInfo:
    """One item after validation: absolute (offset, length) extents in read order."""

    item_id: int
    name: str
    content_type: str
    extents: tuple[tuple[int, int], ...]
    construction_method: int

    @property
    def size(self) -> int:
        return sum(length for _, length in self.extents)


class IsobmffReader:
    """Validated, lazy view of an ARF ISOBMFF file; see the module docstring for the checks.

    Args:
        source: a path, the file bytes, or a seekable binary file object, used only through
            `seek`, `tell` and `read` (an HTTP Range file plugs in here). Closed only if opened here.
        limits: bounds for counts, sizes and depth.
    """

    def __init__(self, source: Source, *, limits: Limits = DEFAULT_LIMITS) -> None:
        self._limits = limits
        self._fp, self._owned = _open_source(source)
        self._closed = False
        self._items: dict[str, ItemInfo] = {}
        self._top: list[tuple[str, int]] = []
        self._mdats: list[tuple[int, int]] = []
        self._in_moov: set[tuple[int, int]] = set()  # recorded tracks' CONFIG extents (`_add_recorded`)
        # The meta box, kept after open as the zip reader keeps its central directory.
        self._meta_at, self._meta_bytes = 0, b""
        self._tracks: list[TrackInfo] | None = None
        self._keep: frozenset[str] = frozenset()
        self._kept: dict[str, bytes] = {}
        self._moov: Box | None = None
        self._moofs: list[Box] = []
        self._boxes = 0
        try:
            self._fp.seek(0, os.SEEK_END)
            self._size = self._fp.tell()
            self._parse()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ public API

    @property
    def file_size(self) -> int:
        return self._size

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def brands(self) -> tuple[str, ...]:
        """Major brand first, then the compatible brands, as in `ftyp`."""
        return self._brands

    @property
    def boxes(self) -> int:
        """Boxes the open-time walk counted against `Limits.max_boxes`: what a recorder
        appending fragments must keep under the limit for the file to open again."""
        return self._boxes

    @property
    def fragmented(self) -> bool:
        """Whether the tracks' samples are in movie fragments (`moof`, decision I15)."""
        return bool(self._moofs)

    @property
    def meta_range(self) -> tuple[int, int]:
        """(offset, size) of the file-level `meta` box: what a partial reader fetches first."""
        return self._meta.offset, self._meta.size

    @property
    def entries(self) -> list[EntryInfo]:
        return [self.info(name) for name in self._items]

    def names(self) -> list[str]:
        return list(self._items)

    def item(self, name: str) -> ItemInfo:
        found = self._items.get(name)
        if found is None:
            raise EntryNotFound("no such item", entry=name)
        return found

    def info(self, name: str) -> EntryInfo:
        """The item as a zip-reader `EntryInfo`: always STORED (items are never compressed);
        `offset` is its first extent's, `crc32` 0 (ISOBMFF has none)."""
        it = self.item(name)
        first = it.extents[0][0] if it.extents else 0
        return EntryInfo(name, first, it.size, it.size, 0, 0, 0, False)

    def __contains__(self, name: object) -> bool:
        return name in self._items

    def __len__(self) -> int:
        return len(self._items)

    def data_offset(self, name: str) -> int:
        return self.info(name).offset

    def read(self, name: str) -> bytes:
        kept = self._kept.get(name)
        if kept is not None:
            return kept
        data = b"".join(self.iter_data(name))
        if name in self._keep:
            self._kept[name] = data
        return data

    def keep_read(self, names: Iterable[str]) -> None:
        """Keep these items' bytes after their first `read`, until `release_kept` (the zip
        reader's seam: one validation reads a sliced item once, here from a remote file too)."""
        self._keep = frozenset(names)

    def release_kept(self) -> None:
        self._keep = frozenset()
        self._kept.clear()

    def iter_data(self, name: str) -> Iterator[bytes]:
        it = self.item(name)
        for offset, length in it.extents:
            done = 0
            while done < length:
                n = min(_CHUNK, length - done)
                yield self._read_at(offset + done, n, entry=name)
                done += n

    def open(self, name: str) -> BinaryIO:
        return io.BufferedReader(_ChunkStream(self.iter_data(name)), _CHUNK)

    def read_range(self, name: str, start: int, end: int) -> bytes:
        """Bytes `start..end` of an item, reading only the extents' bytes that hold them."""
        it = self.item(name)
        if not 0 <= start <= end <= it.size:
            raise EntryNotFound(f"range {start}..{end} outside a {it.size}-byte item", entry=name)
        parts = []
        pos = 0
        for offset, length in it.extents:
            lo, hi = max(start, pos), min(end, pos + length)
            if lo < hi:
                parts.append(self._read_at(offset + lo - pos, hi - lo, entry=name))
            pos += length
            if pos >= end:
                break
        return b"".join(parts)

    @property
    def tracks(self) -> list[TrackInfo]:
        """Timed-metadata animation tracks (`moov`); the sample tables are read and checked on
        first use (`track.parse_moov`), raising as the open-time checks do."""
        if self._tracks is None:
            self._tracks = [] if self._moov is None else parse_moov(
                self._read_at, self._moov, self._mdats, BoxCounter(self._limits), self._limits, self._moofs)
        return list(self._tracks)

    def track(self, item: str) -> TrackInfo:
        for t in self.tracks:
            if t.item == item:
                return t
        raise EntryNotFound("no animation track over this item", entry=item)

    def read_samples(self, item: str, sequence: str | None = None) -> Iterator[tuple[int, bytes]]:
        """(timestamp, AAU bytes) of a track's samples, or only of one named sequence: found by
        sample-group and sample-table lookups, reading nothing but those samples. A protected
        track's (`TrackInfo.protection`) are its CENC samples as stored: their heads in clear,
        their entries encrypted (the key is `arfsec.security.cenc.track_key`'s)."""
        t = self.track(item)
        first, count = 0, t.sample_count
        if sequence is not None:
            if sequence not in t.sequences:
                raise EntryNotFound(f"no sample group names sequence {sequence!r}", entry=item)
            first, count = t.sequences[sequence]
        for i in range(first, first + count):
            yield t.times[i], self._read_at(t.offsets[i], t.sizes[i], entry=item)

    def iter_raw(self, name: str) -> Iterator[bytes]:
        """The stored bytes: items are never compressed, so the same as `iter_data`."""
        return self.iter_data(name)

    def read_range_into(self, name: str, start: int, buf: bytearray | memoryview) -> None:
        """`read_range(name, start, start + len(buf))` into `buf`."""
        view = memoryview(buf).cast("B")
        view[:] = self.read_range(name, start, start + len(view))

    def verify_layout(self) -> None:
        """Every byte of the file is explained: top-level boxes are only `ftyp`, `meta`, `mdat`,
        `moov` and `moof` (their samples are views into items), `free` and `skip`, and every
        `mdat` byte belongs to exactly one item extent (`StrayBytes` names the first unexplained byte)."""
        for kind, offset in self._top:
            if kind not in ("ftyp", "meta", "mdat", "moov", "moof", "free", "skip"):
                raise StrayBytes(f"top-level box {kind!r} is not part of an ARF package", entry=kind, offset=offset)
        # every item extent but a recorded track's CONFIG (its `arfC` payload, in moov: I18)
        covered = sorted((start, start + length) for it in self._items.values() if it.construction_method == 0
                         for start, length in it.extents if (start, length) not in self._in_moov)
        spans = iter(covered)
        nxt = next(spans, None)
        for lo, hi in self._mdats:
            pos = lo
            while pos < hi:
                if nxt is None or nxt[0] != pos:
                    raise StrayBytes("mdat bytes that belong to no item", entry="mdat", offset=pos)
                pos = nxt[1]
                nxt = next(spans, None)

    def verify(self) -> None:
        """Read every item once (ISOBMFF has no checksums: this proves the bytes are there)."""
        for name in self._items:
            for _ in self.iter_data(name):
                pass

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            if self._owned:
                self._fp.close()

    def __enter__(self) -> IsobmffReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"IsobmffReader({len(self._items)} items, {self._size} bytes)"

    # ------------------------------------------------------------------ reading

    def _read_at(self, offset: int, n: int, *, entry: str | None = None) -> bytes:
        lo = offset - self._meta_at
        if lo >= 0 and lo + n <= len(self._meta_bytes):  # idat items: no second read of meta
            return self._meta_bytes[lo:lo + n]
        return read_exactly(self._fp, offset, n, self._size, entry=entry)

    # ------------------------------------------------------------------ open-time checks

    def _parse(self) -> None:
        read = self._read_at
        counter = BoxCounter(self._limits)
        head = read_header(read, 0, self._size, "", to_end_ok=False) if self._size >= 8 else None
        if head is None or head.type != "ftyp":
            raise IsobmffError("not an ISOBMFF file: no ftyp box at offset 0", box="ftyp", offset=0)
        self._brands = self._parse_ftyp(head)
        seen: set[str] = set()
        mdats: list[tuple[int, int]] = []
        meta: Box | None = None
        moov: Box | None = None
        for b in iter_children(read, 0, self._size, "", 0, counter, to_end_ok=True):
            if b.type in _TOP_SINGLETONS:
                if b.type in seen:
                    raise DuplicateBox("a second top-level box of this type", box=b.path, offset=b.offset)
                seen.add(b.type)
            if b.type == "ftyp" and b.offset != 0:
                raise IsobmffError("ftyp must be the first box", box=b.path, offset=b.offset)
            if b.type == "mdat":
                mdats.append((b.start, b.end))
            elif b.type == "meta":
                meta = b
            elif b.type == "moov":
                moov = b
            elif b.type == "moof":
                if moov is None:
                    raise IsobmffError("a movie fragment before moov", box=b.path, offset=b.offset)
                self._moofs.append(b)
            walk(read, b, 0, counter)
            self._top.append((b.type, b.offset))
        self._mdats = mdats
        if meta is None:
            raise IsobmffError("no file-level meta box: not an ARF package", box="meta", offset=self._size)
        if meta.size > self._limits.max_meta_size:
            raise LimitExceeded("max_meta_size", meta.size, self._limits.max_meta_size,
                                where=f"box 'meta' at byte offset {meta.offset}")
        self._meta = meta
        data = read(meta.offset, meta.size)
        self._parse_meta(meta, data, mdats, counter)
        self._boxes = counter.count
        self._meta_at, self._meta_bytes = meta.offset, data
        # Sample tables are read on first use of `tracks`: opening for items (Package.open,
        # a LOD over HTTP Range) must not pay for an hour of sample tables. A recording's
        # (brand `arfr`) are read now: its recorded tracks are entries (decision I18).
        self._moov = moov
        if lay.RECORDING in self._brands:
            self._add_recorded()

    def _add_recorded(self) -> None:
        """Each track of a recording without an item of its own is the entry its handler
        names: CONFIG (the `arfC` payload) then the samples in order, as extents of the file,
        under the item-name rules, inside `animations/`, ending `.aau`, sharing no name."""
        names = NameIndex()
        for name in self._items:
            names.add(name, False)
        total = sum(it.size for it in self._items.values())
        for t in self.tracks:
            if t.item in self._items:
                continue
            where = self._moov.offset if self._moov is not None else 0
            check_name(t.item, self._limits, offset=where)
            if not (t.item.startswith("animations/") and t.item.endswith(".aau")) or t.item.count("/") != 1:
                raise IsobmffError(f"a recorded track names {t.item!r}, not animations/NAME.aau", box="moov",
                                   entry=t.item, offset=where)
            names.add(t.item, False, offset=where)
            extents = [(t.config_at, len(t.config))]
            self._in_moov.add(extents[0])
            for offset, size in zip(t.offsets, t.sizes, strict=True):
                last = extents[-1]
                if last[0] + last[1] == offset and len(extents) > 1:
                    extents[-1] = (last[0], last[1] + size)  # back to back in one fragment's mdat
                else:
                    extents.append((offset, size))
            item = ItemInfo(0, t.item, "application/octet-stream", tuple(extents), 0)
            if item.size > self._limits.max_entry_size:
                raise LimitExceeded("max_entry_size", item.size, self._limits.max_entry_size,
                                    where=f"recorded track {t.item!r}")
            total += item.size
            if total > self._limits.max_total_size:
                raise LimitExceeded("max_total_size", total, self._limits.max_total_size)
            self._items[t.item] = item
        # as for items (I6): no byte is read as two entries (the recorded samples are checked
        # to lie in an mdat; here, that no other entry's extent holds them)
        shared = _first_overlap(((it.name, it.extents) for it in self._items.values() if it.construction_method == 0),
                                empty=False)
        if shared is not None:
            a, b, b_start = shared
            raise OverlappingExtents(f"{b!r} shares bytes from {b_start} with {a!r}", box="moof", entry=b,
                                     offset=b_start)

    def _parse_ftyp(self, b: Box) -> tuple[str, ...]:
        payload = self._read_at(b.start, b.payload_size)
        if len(payload) < 8 or len(payload) % 4:
            raise IsobmffError(f"ftyp payload of {len(payload)} bytes is not whole brands", box="ftyp", offset=0)
        brands = [payload[0:4]] + [payload[i:i + 4] for i in range(8, len(payload), 4)]
        names = tuple(x.decode("latin-1") for x in brands)
        if lay.BRAND not in names:
            raise UnsupportedBox(f"brand {lay.BRAND!r} is neither the major nor a compatible brand "
                                 f"(brands: {', '.join(names)})", box="ftyp", offset=0)
        return names

    def _parse_meta(self, meta: Box, data: bytes, mdats: list[tuple[int, int]], counter: BoxCounter) -> None:
        base = meta.offset

        def read(offset: int, n: int) -> bytes:
            return data[offset - base:offset - base + n]

        version, _ = read_full_header(read, meta)
        if version != 0:
            raise UnsupportedBox(f"meta version {version}", box="meta", offset=meta.offset)
        children: dict[str, Box] = {}
        for b in iter_children(read, meta.start + 4, meta.end, "meta", 1, counter):
            if b.type in _META_SINGLETONS:
                if b.type in children:
                    raise DuplicateBox("a second box of this type in meta", box=b.path, offset=b.offset)
                children[b.type] = b
            walk(read, b, 1, counter)
        for need in ("hdlr", "pitm", "iinf", "iloc"):
            if need not in children:
                raise IsobmffError(f"meta has no {need} box", box="meta", offset=meta.offset)
        _check_handler(read, children["hdlr"])
        primary = _parse_pitm(read, children["pitm"])
        infos = self._parse_iinf(read, children["iinf"], counter)
        idat = children.get("idat")
        locations = self._parse_iloc(read, children["iloc"], infos, mdats,
                                     (idat.start, idat.end) if idat else None)
        missing = [i for i in infos if i not in locations]
        if missing:
            name = infos[missing[0]][0]
            raise IsobmffError(f"item {missing[0]} has no location in iloc", box="meta/iloc",
                               entry=name, offset=children["iloc"].offset)
        if primary not in infos:
            raise IsobmffError(f"primary item {primary} is not in iinf", box="meta/pitm",
                               offset=children["pitm"].offset)
        if infos[primary][0] != lay.DOCUMENT_ITEM:
            raise IsobmffError(f"the primary item is {infos[primary][0]!r}, not {lay.DOCUMENT_ITEM}",
                               box="meta/pitm", offset=children["pitm"].offset)
        _check_overlaps(locations, infos, children["iloc"].offset)
        order = sorted(infos, key=lambda i: (i != primary, i))
        for item_id in order:
            name, ctype = infos[item_id]
            method, extents = locations[item_id]
            self._items[name] = ItemInfo(item_id, name, ctype, extents, method)

    def _parse_iinf(self, read: ReadAt, b: Box, counter: BoxCounter) -> dict[int, tuple[str, str]]:
        version, _ = read_full_header(read, b)
        width = 2 if version == 0 else 4
        if version > 1:
            raise UnsupportedBox(f"iinf version {version}", box=b.path, offset=b.offset)
        if b.payload_size < 4 + width:
            raise IsobmffError("too small for its entry count", box=b.path, offset=b.offset)
        count = int.from_bytes(read(b.start + 4, width), "big")
        if count > self._limits.max_entries:
            raise LimitExceeded("max_entries", count, self._limits.max_entries,
                                where=f"box {b.path!r} at byte offset {b.offset}")
        if count * _INFE_MIN > b.payload_size - 4 - width:
            raise IsobmffError(f"entry count {count} cannot fit in {b.payload_size} bytes",
                               box=b.path, offset=b.offset)
        infos: dict[int, tuple[str, str]] = {}
        names = NameIndex()
        seen = 0
        for child in iter_children(read, b.start + 4 + width, b.end, b.path, 2, counter):
            if child.type != "infe":
                continue
            seen += 1
            if seen > count:
                raise IsobmffError(f"more infe boxes than the entry count {count}", box=child.path,
                                   offset=child.offset)
            item_id, name, ctype = _parse_infe(read, child, self._limits)
            if item_id in infos:
                raise IsobmffError(f"duplicate item_ID {item_id}", box=child.path, entry=name, offset=child.offset)
            names.add(name, False, offset=child.offset)
            infos[item_id] = (name, ctype)
        if seen != count:
            raise IsobmffError(f"entry count {count} but {seen} infe boxes", box=b.path, offset=b.offset)
        return infos

    def _parse_iloc(self, read: ReadAt, b: Box, infos: dict[int, tuple[str, str]], mdats: list[tuple[int, int]],
                    idat: tuple[int, int] | None) -> dict[int, tuple[int, tuple[tuple[int, int], ...]]]:
        lim = self._limits
        version, _ = read_full_header(read, b)
        if version > 2:
            raise UnsupportedBox(f"iloc version {version}", box=b.path, offset=b.offset)
        end = b.end
        pos = b.start + 4
        cur = _Cursor(read, pos, end, b)
        sizes = cur.u(1)
        offset_size, length_size = sizes >> 4, sizes & 15
        more = cur.u(1)
        base_size, index_size = more >> 4, (more & 15 if version else 0)
        for label, width in (("offset_size", offset_size), ("length_size", length_size),
                             ("base_offset_size", base_size), ("index_size", index_size)):
            if width not in (0, 4, 8):
                raise IsobmffError(f"{label} {width} is not 0, 4 or 8", box=b.path, offset=b.offset)
        id_width = 4 if version == 2 else 2
        count = cur.u(id_width)
        if count > lim.max_entries:
            raise LimitExceeded("max_entries", count, lim.max_entries,
                                where=f"box {b.path!r} at byte offset {b.offset}")
        min_record = id_width + (2 if version else 0) + 2 + base_size + 2
        if count * min_record > end - cur.pos:
            raise IsobmffError(f"item count {count} cannot fit in {b.payload_size} bytes", box=b.path,
                               offset=b.offset)
        out: dict[int, tuple[int, tuple[tuple[int, int], ...]]] = {}
        total = 0
        for _ in range(count):
            record = cur.pos
            item_id = cur.u(id_width)
            method = cur.u(2) & 15 if version else 0
            dref = cur.u(2)
            base_offset = cur.u(base_size)
            n_extents = cur.u(2)
            name = infos[item_id][0] if item_id in infos else None
            if name is None:
                raise IsobmffError(f"iloc lists item {item_id}, which iinf does not", box=b.path, offset=record)
            if item_id in out:
                raise IsobmffError(f"item {item_id} is listed twice", box=b.path, entry=name, offset=record)
            if dref != 0:
                raise UnsupportedBox(f"data_reference_index {dref}: item data in another file", box=b.path,
                                     entry=name, offset=record)
            if method == 2:
                raise UnsupportedBox("construction method 2 (item offset): extents through other items "
                                     "are refused", box=b.path, entry=name, offset=record)
            if method > 2:
                raise UnsupportedBox(f"construction method {method}", box=b.path, entry=name, offset=record)
            if n_extents > lim.max_item_extents:
                raise LimitExceeded("max_item_extents", n_extents, lim.max_item_extents,
                                    where=f"box {b.path!r} item {name!r} at byte offset {record}")
            if method == 1 and idat is None:
                raise ExtentOutOfBounds("construction method 1 but meta has no idat", box=b.path,
                                        entry=name, offset=record)
            regions = [idat] if method == 1 and idat else mdats
            region_name = "idat" if method == 1 else "mdat"
            extents = []
            size = 0
            for _ in range(n_extents):
                cur.u(index_size)
                rel = cur.u(offset_size)
                length = cur.u(length_size)
                if length == 0:
                    raise UnsupportedBox("extent_length 0 (to the end of the data) is ambiguous; refused",
                                         box=b.path, entry=name, offset=record)
                start = base_offset + rel + (idat[0] if method == 1 and idat else 0)
                stop = start + length
                if not any(lo <= start and stop <= hi for lo, hi in regions):
                    where = "past the end of the file" if stop > self._size else f"outside every {region_name} payload"
                    raise ExtentOutOfBounds(f"extent {start}..{stop} lies {where}", box=b.path, entry=name,
                                            offset=record)
                extents.append((start, length))
                size += length
            if size > lim.max_entry_size:
                raise LimitExceeded("max_entry_size", size, lim.max_entry_size, where=f"item {name!r}")
            total += size
            if total > lim.max_total_size:
                raise LimitExceeded("max_total_size", total, lim.max_total_size, where=f"item {name!r}")
            out[item_id] = (method, tuple(extents))
        return out


# ---------------------------------------------------------------------- helpers

class _Cursor:
    """Big-endian fields read in order from a box, refusing to run past its end."""

    def __init__(self, read: ReadAt, pos: int, end: int, b: Box) -> None:
        self._read = read
        self.pos = pos
        self._end = end
        self._box = b

    def u(self, width: int) -> int:
        if width == 0:
            return 0
        if self.pos + width > self._end:
            raise IsobmffError("a field runs past the end of the box", box=self._box.path, offset=self.pos)
        value = int.from_bytes(self._read(self.pos, width), "big")
        self.pos += width
        return value


def _check_handler(read: ReadAt, b: Box) -> None:
    if b.payload_size < 4 + 4 + 4 + 12:
        raise IsobmffError("too small for a handler", box=b.path, offset=b.offset)
    handler = read(b.start + 8, 4).decode("latin-1")
    if handler != lay.HANDLER:
        raise UnsupportedBox(f"handler {handler!r} is not {lay.HANDLER!r}: not an ARF meta box", box=b.path,
                             offset=b.offset)


def _parse_pitm(read: ReadAt, b: Box) -> int:
    version, _ = read_full_header(read, b)
    cur = _Cursor(read, b.start + 4, b.end, b)
    return cur.u(2 if version == 0 else 4)


def _cstring(data: bytes, pos: int, b: Box, what: str) -> tuple[bytes, int]:
    nul = data.find(b"\0", pos)
    if nul == -1:
        raise IsobmffError(f"{what} has no terminating NUL inside the box", box=b.path, offset=b.offset)
    return data[pos:nul], nul + 1


def _parse_infe(read: ReadAt, b: Box, limits: Limits) -> tuple[int, str, str]:
    version, _ = read_full_header(read, b)
    if version not in (2, 3):
        raise UnsupportedBox(f"infe version {version} (2 or 3 expected)", box=b.path, offset=b.offset)
    data: bytes = read(b.start + 4, b.payload_size - 4)
    width = 2 if version == 2 else 4
    if len(data) < width + 6:
        raise IsobmffError("too small for an item entry", box=b.path, offset=b.offset)
    item_id = int.from_bytes(data[:width], "big")
    protection = int.from_bytes(data[width:width + 2], "big")
    item_type = data[width + 2:width + 6].decode("latin-1")
    if protection:
        raise UnsupportedBox("protected items (item_protection_index) are not read yet", box=b.path,
                             offset=b.offset)
    raw_name, pos = _cstring(data, width + 6, b, "item_name")
    name = decode_name(raw_name, True, offset=b.offset)
    if check_name(name, limits, offset=b.offset):
        raise IsobmffError("an item name cannot be a directory", box=b.path, entry=name, offset=b.offset)
    ctype = ""
    if item_type == lay.ITEM_TYPE:
        raw_type, pos = _cstring(data, pos, b, "content_type")
        ctype = raw_type.decode("utf-8", "replace")
    return item_id, name, ctype


def _check_overlaps(locations: dict[int, tuple[int, tuple[tuple[int, int], ...]]],
                    infos: dict[int, tuple[str, str]], iloc_offset: int) -> None:
    shared = _first_overlap((infos[item_id][0], extents) for item_id, (_, extents) in locations.items())
    if shared is not None:
        a, b, b_start = shared
        raise OverlappingExtents(f"item {b!r} shares bytes from {b_start} with item {a!r}", box="meta/iloc",
                                 entry=b, offset=iloc_offset)


def _first_overlap(named: Iterable[tuple[str, Sequence[tuple[int, int]]]], *,
                   empty: bool = True) -> tuple[str, str, int] | None:
    """The first two entries sharing a byte, by file order (a, b, where b's shared bytes start);
    `empty=False` leaves out zero-length extents."""
    spans = sorted((start, start + length, name) for name, extents in named for start, length in extents
                   if empty or length)
    for (_, a_end, a), (b_start, _, b) in itertools.pairwise(spans):
        if b_start < a_end:
            return a, b, b_start
    return None


class _ChunkStream(io.RawIOBase):
    def __init__(self, chunks: Iterator[bytes]) -> None:
        self._chunks = chunks
        self._buf = b""

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: memoryview) -> int:  # type: ignore[override]
        while not self._buf:
            nxt = next(self._chunks, None)
            if nxt is None:
                return 0
            self._buf = nxt
        n = min(len(buffer), len(self._buf))
        buffer[:n] = self._buf[:n]
        self._buf = self._buf[n:]
        return n


def _open_source(source: Source) -> tuple[BinaryIO, bool]:
    if isinstance(source, bytes | bytearray | memoryview):
        return io.BytesIO(source), True
    if isinstance(source, str | os.PathLike):
        return open(source, "rb", buffering=0), True
    for attr in ("read", "seek", "tell"):
        if not callable(getattr(source, attr, None)):
            raise TypeError(f"IsobmffReader needs a path, bytes or a binary file; got {source!r}")
    return source, False

