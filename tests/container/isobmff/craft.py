"""Byte-by-byte builder of ISOBMFF ARF files, valid or hostile, independent of our writer."""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from arfsec.container.isobmff.boxes import box, full_box

Extent = tuple[int, int]  # offset relative to the mdat payload start (or idat), length


@dataclass
class Item:
    name: str
    data: bytes
    item_id: int = 0
    method: int = 0
    # Absolute extents are computed from `data` unless given: (offset relative to the mdat
    # payload, length) pairs, for lies.
    extents: Sequence[Extent] | None = None


def ftyp(major: bytes = b"arf1", compatible: Sequence[bytes] = (b"arf1", b"isom")) -> bytes:
    return box("ftyp", major, b"\0\0\0\0", *compatible)


def hdlr(handler: bytes = b"arfd") -> bytes:
    return full_box("hdlr", 0, 0, b"\0" * 4, handler, bytes(12), b"ARF\0")


def pitm(item_id: int = 1) -> bytes:
    return full_box("pitm", 0, 0, struct.pack(">H", item_id))


def infe(item_id: int, name: bytes, *, version: int = 2, protection: int = 0) -> bytes:
    return full_box("infe", version, 0, struct.pack(">HH", item_id, protection), b"mime", name + b"\0",
                    b"application/octet-stream\0")


def iinf(entries: Sequence[bytes], count: int | None = None) -> bytes:
    return full_box("iinf", 0, 0, struct.pack(">H", len(entries) if count is None else count), *entries)


def iloc(records: Sequence[tuple[int, int, Sequence[Extent]]], *, count: int | None = None,
         dref: int = 0, version: int = 1) -> bytes:
    parts = [bytes([0x88, 0]), struct.pack(">H", len(records) if count is None else count)]
    for item_id, method, extents in records:
        parts.append(struct.pack(">HHHH", item_id, method, dref, len(extents)))
        parts += [struct.pack(">QQ", o % (1 << 64), n) for o, n in extents]
    return full_box("iloc", version, 0, *parts)


@dataclass
class Built:
    data: bytes
    mdat_start: int  # absolute offset of the mdat payload
    meta_offset: int
    iloc_offset: int


@dataclass
class Spec:
    items: list[Item]
    top_before: bytes = b""  # boxes between ftyp and meta
    top_after: bytes = b""  # boxes after mdat
    meta_extra: bytes = b""  # boxes appended inside meta
    handler: bytes = b"arfd"
    primary: int = 1
    iinf_count: int | None = None
    iloc_count: int | None = None
    dref: int = 0
    mutate_iloc: Callable[[bytes], bytes] | None = None
    infe_version: int = 2
    brands: tuple[bytes, Sequence[bytes]] = (b"arf1", (b"arf1", b"isom"))
    extra_infe: list[bytes] = field(default_factory=list)


def build(spec: Spec) -> Built:
    """ftyp, spec.top_before, meta (hdlr pitm iloc iinf [extra]), mdat (items in order), top_after."""
    for i, it in enumerate(spec.items, 1):
        it.item_id = it.item_id or i
    head = ftyp(*spec.brands) + spec.top_before

    def meta_for(mdat_start: int) -> tuple[bytes, int]:
        records = []
        pos = 0
        for it in spec.items:
            ext = it.extents if it.extents is not None else ([(pos, len(it.data))] if it.data else [])
            records.append((it.item_id, it.method, [(mdat_start + o, n) for o, n in ext]))
            pos += len(it.data)
        loc = iloc(records, count=spec.iloc_count, dref=spec.dref)
        if spec.mutate_iloc:
            loc = spec.mutate_iloc(loc)
        infes = [infe(it.item_id, it.name.encode(), version=spec.infe_version) for it in spec.items]
        inner = hdlr(spec.handler) + pitm(spec.primary)
        meta = full_box("meta", 0, 0, inner, loc, iinf(infes + spec.extra_infe, spec.iinf_count),
                        spec.meta_extra)
        return meta, len(inner) + 12

    meta0, _ = meta_for(0)
    mdat_start = len(head) + len(meta0) + 8
    meta, iloc_rel = meta_for(mdat_start)
    assert len(meta) == len(meta0)
    payload = b"".join(it.data for it in spec.items)
    data = head + meta + box("mdat", payload) + spec.top_after
    return Built(data, mdat_start, len(head), len(head) + iloc_rel)


def basic(**kw: object) -> Spec:
    return Spec([Item("arf.json", b'{"k":1}'), Item("meshes/a.glb", b"A" * 64), Item("t.png", b"P" * 32)],
                **kw)  # type: ignore[arg-type]
