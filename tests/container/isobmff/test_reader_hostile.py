"""Hostile ISOBMFF files, each built byte by byte (craft.py), against IsobmffReader: the twin of
tests/container/test_reader_hostile.py. One test per attack; each asserts the typed error, the box
path and byte offset it names, and that the file on disk did not change."""

from __future__ import annotations

import struct
import tracemalloc

import pytest

from arfsec.container.isobmff.boxes import box, full_box
from arfsec.container.isobmff.reader import IsobmffReader
from arfsec.errors import (
    BoxOutOfBounds,
    DuplicateBox,
    ExtentOutOfBounds,
    IsobmffError,
    LimitExceeded,
    NameCollision,
    OverlappingExtents,
    StrayBytes,
    UnsafePath,
    UnsupportedBox,
)
from arfsec.limits import DEFAULT_LIMITS
from tests.conftest import CountingFile
from tests.container.isobmff import craft
from tests.container.isobmff.craft import Item, Spec, basic, build


def _refused(tmp_path, data: bytes, exc: type[Exception], box_path: str | None = None, **kw):
    path = tmp_path / "hostile.mp4"
    path.write_bytes(data)
    with pytest.raises(exc) as err:
        IsobmffReader(path, **kw)
    assert path.read_bytes() == data  # nothing moved
    if box_path is not None:
        assert err.value.box == box_path  # type: ignore[attr-defined]
        assert err.value.offset is not None  # type: ignore[attr-defined]
        assert "byte offset" in str(err.value)
    return err.value


# ---------------------------------------------------------------- identity: ftyp, brand, handler


def test_a_file_without_ftyp_first_is_refused(tmp_path):
    data = build(basic()).data
    e = _refused(tmp_path, box("free", b"x") + data, IsobmffError, "ftyp")
    assert e.offset == 0


def test_another_brand_is_refused(tmp_path):
    _refused(tmp_path, build(basic(brands=(b"heic", (b"mif1",)))).data, UnsupportedBox, "ftyp")


def test_a_ftyp_of_broken_brands_is_refused(tmp_path):
    data = bytearray(build(basic()).data)
    bad = box("ftyp", b"arf1\0\0\0\0arf") + bytes(data[24:])
    _refused(tmp_path, bad, IsobmffError, "ftyp")


def test_another_handler_is_refused(tmp_path):
    _refused(tmp_path, build(basic(handler=b"pict")).data, UnsupportedBox, "meta/hdlr")


def test_a_file_without_meta_is_refused(tmp_path):
    _refused(tmp_path, craft.ftyp() + box("mdat", b"x"), IsobmffError, "meta")


# ---------------------------------------------------------------- box-size lies


def test_meta_size_past_the_end_of_the_file_is_refused(tmp_path):
    built = build(basic())
    data = bytearray(built.data)
    struct.pack_into(">I", data, built.meta_offset, len(data) * 2)
    e = _refused(tmp_path, bytes(data), BoxOutOfBounds, "meta")
    assert e.offset == built.meta_offset


def test_box_smaller_than_its_header_is_refused(tmp_path):
    built = build(basic(top_after=struct.pack(">I4s", 3, b"free")))
    e = _refused(tmp_path, built.data, BoxOutOfBounds, "free")
    assert e.offset == len(built.data) - 8


def test_size_zero_before_the_last_box_is_refused(tmp_path):
    # size 0 means "to the end": legal only for the last top-level box, and never inside meta.
    built = build(basic(meta_extra=struct.pack(">I4s", 0, b"free")))
    _refused(tmp_path, built.data, BoxOutOfBounds, "meta/free")


def test_a_child_box_past_meta_is_refused(tmp_path):
    lie = struct.pack(">I4s", 4096, b"free")
    built = build(basic(meta_extra=lie))
    _refused(tmp_path, built.data, BoxOutOfBounds, "meta/free")


def test_largesize_lie_is_refused(tmp_path):
    built = build(basic(top_after=struct.pack(">I4sQ", 1, b"free", 1 << 62)))
    _refused(tmp_path, built.data, BoxOutOfBounds, "free")


def test_unknown_boxes_are_skipped_by_size(tmp_path):
    built = build(basic(top_before=box("zzzz", b"?" * 40), meta_extra=box("yyyy", b"!" * 9),
                        top_after=box("uuid", bytes(16), b"u")))
    with IsobmffReader(built.data) as r:
        assert r.read("t.png") == b"P" * 32


# ---------------------------------------------------------------- duplicates


def test_a_second_meta_is_refused(tmp_path):
    built = build(basic())
    meta = built.data[built.meta_offset:built.mdat_start - 8]
    e = _refused(tmp_path, built.data + meta, DuplicateBox, "meta")
    assert e.offset == len(built.data)


def test_a_second_ftyp_is_refused(tmp_path):
    _refused(tmp_path, build(basic(top_after=craft.ftyp())).data, DuplicateBox, "ftyp")


def test_a_second_iloc_in_meta_is_refused(tmp_path):
    _refused(tmp_path, build(basic(meta_extra=craft.iloc([]))).data, DuplicateBox, "meta/iloc")


def test_a_second_pitm_in_meta_is_refused(tmp_path):
    _refused(tmp_path, build(basic(meta_extra=craft.pitm(2))).data, DuplicateBox, "meta/pitm")


# ---------------------------------------------------------------- depth bombs and box counts


def test_depth_bomb_is_refused_in_bounded_memory(tmp_path):
    inner = box("free")
    for _ in range(10_000):
        inner = box("udta", inner)
    built = build(basic(top_after=inner))
    tracemalloc.start()
    try:
        e = _refused(tmp_path, built.data, LimitExceeded)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert e.limit == "max_box_depth" and "udta/udta" in str(e) and "byte offset" in str(e)
    assert peak < 2 * len(built.data) + (1 << 20)


def test_box_count_bomb_is_refused(tmp_path):
    built = build(basic(top_after=box("moov", box("free") * 2000)))
    e = _refused(tmp_path, built.data, LimitExceeded, limits=DEFAULT_LIMITS.with_(max_boxes=500))
    assert e.limit == "max_boxes"


# ---------------------------------------------------------------- huge counts


def test_huge_iinf_count_is_refused_before_allocation(tmp_path):
    e = _refused(tmp_path, build(basic(iinf_count=60_000)).data, LimitExceeded,
                 limits=DEFAULT_LIMITS.with_(max_entries=1000))
    assert e.limit == "max_entries" and "meta/iinf" in str(e)


def test_iinf_count_that_cannot_fit_its_box_is_refused(tmp_path):
    _refused(tmp_path, build(basic(iinf_count=60_000)).data, IsobmffError, "meta/iinf")


def test_iinf_count_below_its_infe_boxes_is_refused(tmp_path):
    _refused(tmp_path, build(basic(iinf_count=2)).data, IsobmffError, "meta/iinf/infe")


def test_huge_iloc_count_is_refused_before_allocation(tmp_path):
    tracemalloc.start()
    try:
        _refused(tmp_path, build(basic(iloc_count=65_535)).data, IsobmffError, "meta/iloc")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 1 << 20


def test_huge_extent_count_is_refused(tmp_path):
    def many(loc: bytes) -> bytes:  # item 2's extent count (after 4+2+2 + item 1's record of 8+16)
        loc = bytearray(loc)
        struct.pack_into(">H", loc, 8 + 4 + 4 + 24 + 6, 60_000)
        return bytes(loc)
    e = _refused(tmp_path, build(basic(mutate_iloc=many)).data, LimitExceeded)
    assert e.limit == "max_item_extents" and "meta/iloc" in str(e)


def test_item_size_over_the_limit_is_refused(tmp_path):
    e = _refused(tmp_path, build(basic()).data, LimitExceeded, limits=DEFAULT_LIMITS.with_(max_entry_size=40))
    assert e.limit == "max_entry_size"


def test_total_size_over_the_limit_is_refused(tmp_path):
    e = _refused(tmp_path, build(basic()).data, LimitExceeded, limits=DEFAULT_LIMITS.with_(max_total_size=80))
    assert e.limit == "max_total_size"


def test_meta_over_the_limit_is_refused_before_it_is_read():
    data = build(basic(meta_extra=box("free", bytes(100_000)))).data
    f = CountingFile(data)
    with pytest.raises(LimitExceeded, match="max_meta_size"):
        IsobmffReader(f, limits=DEFAULT_LIMITS.with_(max_meta_size=50_000))
    assert f.bytes_read < 1000


# ---------------------------------------------------------------- extents: outside, loops, overlaps


def test_extent_past_the_end_of_the_file_is_refused(tmp_path):
    spec = basic()
    spec.items[1].extents = [(0, 1 << 40)]
    e = _refused(tmp_path, build(spec).data, ExtentOutOfBounds, "meta/iloc")
    assert e.entry == "meshes/a.glb" and "past the end of the file" in str(e)


def test_extent_pointing_into_meta_is_refused(tmp_path):
    # An item whose bytes are the meta box itself (a loop: the index read as data).
    built = build(basic())
    spec = basic()
    spec.items[1].extents = [(built.meta_offset - built.mdat_start, 16)]
    e = _refused(tmp_path, build(spec).data, ExtentOutOfBounds, "meta/iloc")
    assert "outside every mdat payload" in str(e)


def test_extent_running_out_of_mdat_into_the_next_box_is_refused(tmp_path):
    spec = basic(top_after=box("free", bytes(64)))
    spec.items[2].extents = [(64 + 7, 32 + 20)]
    _refused(tmp_path, build(spec).data, ExtentOutOfBounds, "meta/iloc")


def test_overlapping_extents_of_two_items_are_refused(tmp_path):
    spec = basic()
    spec.items[2].extents = [(7 + 60, 32)]  # starts inside meshes/a.glb
    e = _refused(tmp_path, build(spec).data, OverlappingExtents, "meta/iloc")
    assert e.entry in ("t.png", "meshes/a.glb")


def test_one_item_reading_the_same_bytes_twice_is_refused(tmp_path):
    spec = basic()
    spec.items[1].extents = [(7, 64), (7, 64)]  # a 2x "bomb": the same extent listed twice
    _refused(tmp_path, build(spec).data, OverlappingExtents, "meta/iloc")


def test_item_offset_construction_is_refused(tmp_path):
    # Method 2 builds an item from other items' bytes: the only way extents can loop.
    spec = basic()
    spec.items[1].method = 2
    e = _refused(tmp_path, build(spec).data, UnsupportedBox, "meta/iloc")
    assert "construction method 2" in str(e)


def test_idat_construction_without_idat_is_refused(tmp_path):
    spec = basic()
    spec.items[1].method = 1
    _refused(tmp_path, build(spec).data, ExtentOutOfBounds, "meta/iloc")


def test_data_in_another_file_is_refused(tmp_path):
    _refused(tmp_path, build(basic(dref=1)).data, UnsupportedBox, "meta/iloc")


def test_extent_length_zero_is_refused(tmp_path):
    spec = basic()
    spec.items[1].extents = [(7, 0)]
    _refused(tmp_path, build(spec).data, UnsupportedBox, "meta/iloc")


def test_an_item_listed_twice_in_iloc_is_refused(tmp_path):
    def twice(loc: bytes) -> bytes:
        loc = bytearray(loc)
        struct.pack_into(">H", loc, 8 + 4 + 4 + 24, 1)  # item 2's record now names item 1
        return bytes(loc)
    _refused(tmp_path, build(basic(mutate_iloc=twice)).data, IsobmffError, "meta/iloc")


def test_an_iloc_field_past_its_box_is_refused(tmp_path):
    _refused(tmp_path, build(basic(mutate_iloc=lambda loc: loc[:-10])).data, IsobmffError)


def test_an_item_without_location_is_refused(tmp_path):
    spec = basic(extra_infe=[craft.infe(9, b"ghost.bin")])
    e = _refused(tmp_path, build(spec).data, IsobmffError, "meta/iloc")
    assert e.entry == "ghost.bin"


# ---------------------------------------------------------------- item entries and names


@pytest.mark.parametrize("name", [b"../x", b"/abs", b"a\\b", b"C:x", b"a\x01b", b"bad\xff", b"dir/"])
def test_unsafe_item_name_is_refused(name):
    built = build(Spec([Item("arf.json", b"{}")], extra_infe=[craft.infe(2, name)]))
    with pytest.raises(UnsafePath if name != b"dir/" else IsobmffError) as err:
        IsobmffReader(built.data)
    assert err.value.offset is not None


def test_names_colliding_after_case_folding_are_refused(tmp_path):
    spec = Spec([Item("arf.json", b"{}"), Item("Tex.png", b"1"), Item("tex.png", b"2")])
    _refused(tmp_path, build(spec).data, NameCollision)


def test_duplicate_item_ids_are_refused(tmp_path):
    spec = Spec([Item("arf.json", b"{}"), Item("a.bin", b"1", item_id=5), Item("b.bin", b"2", item_id=5)])
    _refused(tmp_path, build(spec).data, IsobmffError, "meta/iinf/infe")


def test_an_item_name_without_nul_is_refused(tmp_path):
    bad = full_box("infe", 2, 0, struct.pack(">HH", 7, 0), b"mime", b"noterm")
    _refused(tmp_path, build(basic(extra_infe=[bad])).data, IsobmffError, "meta/iinf/infe")


def test_old_infe_versions_are_refused(tmp_path):
    _refused(tmp_path, build(basic(infe_version=1)).data, UnsupportedBox, "meta/iinf/infe")


def test_protected_items_are_refused_until_supported(tmp_path):
    bad = full_box("infe", 2, 0, struct.pack(">HH", 7, 1), b"mime", b"p.bin\0x\0")
    _refused(tmp_path, build(basic(extra_infe=[bad])).data, UnsupportedBox, "meta/iinf/infe")


def test_primary_item_that_does_not_exist_is_refused(tmp_path):
    _refused(tmp_path, build(basic(primary=42)).data, IsobmffError, "meta/pitm")


def test_primary_item_that_is_not_the_document_is_refused(tmp_path):
    _refused(tmp_path, build(basic(primary=2)).data, IsobmffError, "meta/pitm")


# ---------------------------------------------------------------- layout: every byte explained


def test_verify_layout_names_mdat_bytes_that_belong_to_no_item():
    spec = basic()
    spec.items.append(Item("pad.bin", b"hidden"))
    spec.items[-1].extents = []  # the bytes are in mdat, but no item owns them
    spec.extra_infe = []
    built = build(spec)
    with IsobmffReader(built.data) as r, pytest.raises(StrayBytes) as err:
        r.verify_layout()
    assert err.value.offset == built.mdat_start + 7 + 64 + 32


def test_verify_layout_refuses_foreign_top_level_boxes():
    built = build(basic(top_after=box("abcd", b"payload")))
    with IsobmffReader(built.data) as r, pytest.raises(StrayBytes) as err:
        r.verify_layout()
    assert err.value.offset == len(built.data) - 15
