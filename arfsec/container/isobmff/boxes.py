"""ISOBMFF box headers (ISO/IEC 14496-12 section 4.2): parse them hardened, write them canonically.

Every structure arfsec reads is found through `read_header`/`iter_children`, so one set of
checks covers every box, in this order:

- the 8-byte header (and the 64-bit `largesize` after `size == 1`, and the 16-byte `usertype`
  after `uuid`) fits before the parent's end (`BoxOutOfBounds`);
- `size == 0` ("to the end of the file") only where the caller allows it: the last top-level
  box (`BoxOutOfBounds` elsewhere);
- the size is at least the header and the box ends at or before its parent's end (a size that
  lies, up or down: `BoxOutOfBounds`);
- nesting depth at most `Limits.max_box_depth` and boxes walked at most `Limits.max_boxes`,
  counted before anything inside is read (`LimitExceeded`, naming the box path and offset);
- children are walked back to back from the parent's payload start to its end; unknown types are
  skipped by their size, never parsed.

Errors name the box path (`meta/iloc`) and the byte offset of the header at fault.
The writer (`box`, `full_box`, `box_header`) chooses the 32-bit size whenever it fits and
`largesize` otherwise, so one input always gives the same bytes.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from arfsec.errors import BoxOutOfBounds, IsobmffError, LimitExceeded
from arfsec.limits import Limits

__all__ = [
    "CONTAINER_BOXES",
    "Box",
    "BoxCounter",
    "ReadAt",
    "box",
    "box_header",
    "full_box",
    "iter_children",
    "read_full_header",
    "read_header",
    "walk",
]

ReadAt = Callable[[int, int], bytes]  # (absolute offset, length) -> exactly that many bytes

_U32_MAX = 0xFFFFFFFF
# Boxes whose payload is nothing but child boxes; `meta` too, after its FullBox header.
# `walk` descends into these to check sizes and depth; everything else is a leaf.
CONTAINER_BOXES = frozenset({
    "moov", "trak", "edts", "mdia", "minf", "dinf", "stbl", "mvex", "moof", "traf", "mfra",
    "udta", "iprp", "ipco", "sinf", "schi", "meco", "grpl", "strk", "tref", "meta",
})
# FullBox containers: 4 bytes of version and flags precede the children.
_FULL_CONTAINERS = frozenset({"meta"})


@dataclass(frozen=True, slots=True)
class Box:
    """One validated box header. `offset` is absolute; `end` is one past its last byte."""

    type: str
    offset: int
    header_size: int
    size: int
    path: str
    usertype: bytes | None = None

    @property
    def start(self) -> int:
        """Absolute offset of the payload (after size, type, largesize and usertype)."""
        return self.offset + self.header_size

    @property
    def end(self) -> int:
        return self.offset + self.size

    @property
    def payload_size(self) -> int:
        return self.size - self.header_size


class BoxCounter:
    """Counts boxes across one file's walk against `Limits.max_boxes`."""

    def __init__(self, limits: Limits) -> None:
        self.limits = limits
        self.count = 0

    def add(self, b: Box) -> None:
        self.count += 1
        if self.count > self.limits.max_boxes:
            raise LimitExceeded("max_boxes", self.count, self.limits.max_boxes,
                                where=f"box {b.path!r} at byte offset {b.offset}")


def _join(parent: str, kind: str) -> str:
    return f"{parent}/{kind}" if parent else kind


def read_header(read: ReadAt, offset: int, parent_end: int, parent: str, *,
                to_end_ok: bool = False) -> Box:
    """The header of the box at `offset`, checked against its parent's end (module docstring)."""
    if offset + 8 > parent_end:
        raise BoxOutOfBounds(f"{parent_end - offset} bytes left for an 8-byte box header",
                             box=parent or "file", offset=offset)
    size, raw_type = struct.unpack(">I4s", read(offset, 8))
    kind = raw_type.decode("latin-1")
    path = _join(parent, kind)
    header = 8
    if size == 1:
        if offset + 16 > parent_end:
            raise BoxOutOfBounds("largesize runs past the parent", box=path, offset=offset)
        (size,) = struct.unpack(">Q", read(offset + 8, 8))
        header = 16
    elif size == 0:
        if not to_end_ok:
            raise BoxOutOfBounds("size 0 (to the end of the file) is allowed only for the last "
                                 "top-level box", box=path, offset=offset)
        size = parent_end - offset
    usertype = None
    if kind == "uuid":
        if offset + header + 16 > parent_end:
            raise BoxOutOfBounds("uuid usertype runs past the parent", box=path, offset=offset)
        usertype = read(offset + header, 16)
        header += 16
    if size < header:
        raise BoxOutOfBounds(f"size {size} is smaller than its {header}-byte header", box=path, offset=offset)
    if offset + size > parent_end:
        where = "the file" if not parent else f"its parent ({parent_end - offset} bytes left)"
        raise BoxOutOfBounds(f"size {size} runs past the end of {where}", box=path, offset=offset)
    return Box(kind, offset, header, size, path, usertype)


def iter_children(read: ReadAt, start: int, end: int, parent: str, depth: int, counter: BoxCounter,
                  *, to_end_ok: bool = False) -> Iterator[Box]:
    """Child boxes lying back to back in `[start, end)`, each checked and counted."""
    if depth > counter.limits.max_box_depth:
        raise LimitExceeded("max_box_depth", depth, counter.limits.max_box_depth,
                            where=f"box {parent!r} at byte offset {start}")
    pos = start
    while pos < end:
        b = read_header(read, pos, end, parent, to_end_ok=to_end_ok)
        counter.add(b)
        yield b
        pos = b.end


def read_full_header(read: ReadAt, b: Box) -> tuple[int, int]:
    """(version, flags) of a FullBox."""
    if b.payload_size < 4:
        raise BoxOutOfBounds("too small for a FullBox version and flags", box=b.path, offset=b.offset)
    word = int.from_bytes(read(b.start, 4), "big")
    return word >> 24, word & 0xFFFFFF


def walk(read: ReadAt, b: Box, depth: int, counter: BoxCounter) -> None:
    """Check the sizes and depth of everything below a container box (leaves are not read)."""
    if b.type not in CONTAINER_BOXES:
        return
    start = b.start + (4 if b.type in _FULL_CONTAINERS else 0)
    if start > b.end:
        raise IsobmffError("too small for its FullBox header", box=b.path, offset=b.offset)
    for child in iter_children(read, start, b.end, b.path, depth + 1, counter):
        walk(read, child, depth + 1, counter)


# ------------------------------------------------------------------ writing


def box_header(kind: str, payload_size: int) -> bytes:
    """A canonical header: 32-bit size when it fits, else `size == 1` and a 64-bit largesize."""
    raw = kind.encode("latin-1")
    if len(raw) != 4:
        raise ValueError(f"box type must be 4 bytes: {kind!r}")
    if payload_size + 8 <= _U32_MAX:
        return struct.pack(">I4s", payload_size + 8, raw)
    return struct.pack(">I4sQ", 1, raw, payload_size + 16)


def box(kind: str, *parts: bytes) -> bytes:
    payload = b"".join(parts)
    return box_header(kind, len(payload)) + payload


def full_box(kind: str, version: int, flags: int, *parts: bytes) -> bytes:
    return box(kind, struct.pack(">I", (version << 24) | flags), *parts)
