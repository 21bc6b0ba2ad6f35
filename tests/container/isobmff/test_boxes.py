"""Box headers: what the writer makes, the reader reads back; every size lie is refused."""

from __future__ import annotations

import struct

import pytest

from arfsec.container.isobmff.boxes import (
    BoxCounter,
    box,
    box_header,
    full_box,
    iter_children,
    read_full_header,
    read_header,
    walk,
)
from arfsec.errors import BoxOutOfBounds, LimitExceeded
from arfsec.limits import DEFAULT_LIMITS


def _reader(data: bytes):
    return lambda off, n: data[off:off + n]


def test_written_boxes_read_back_with_32_bit_sizes():
    data = box("free", b"abc") + full_box("pitm", 0, 0, b"\x00\x01")
    boxes = list(iter_children(_reader(data), 0, len(data), "", 0, BoxCounter(DEFAULT_LIMITS)))
    assert [(b.type, b.offset, b.size, b.header_size) for b in boxes] == [
        ("free", 0, 11, 8), ("pitm", 11, 14, 8)]
    assert read_full_header(_reader(data), boxes[1]) == (0, 0)


def test_largesize_is_read_and_written_only_when_needed():
    assert box_header("mdat", 10) == struct.pack(">I4s", 18, b"mdat")
    big = box_header("mdat", 0xFFFFFFFF)
    assert big == struct.pack(">I4sQ", 1, b"mdat", 0xFFFFFFFF + 16)
    data = struct.pack(">I4sQ", 1, b"free", 20) + b"1234"
    b = read_header(_reader(data), 0, len(data), "")
    assert (b.size, b.header_size, b.payload_size) == (20, 16, 4)


def test_uuid_box_carries_its_usertype():
    data = struct.pack(">I4s", 28, b"uuid") + bytes(range(16)) + b"data"
    b = read_header(_reader(data), 0, len(data), "")
    assert b.usertype == bytes(range(16)) and b.start == 24


@pytest.mark.parametrize("data, why", [
    (struct.pack(">I4s", 4, b"free"), "smaller than its 8-byte header"),
    (struct.pack(">I4s", 100, b"free") + b"x", "past the end of the file"),
    (struct.pack(">I4sQ", 1, b"free", 8), "smaller than its 16-byte header"),
    (struct.pack(">I4s", 1, b"free"), "largesize runs past"),
    (struct.pack(">I4s", 0, b"free"), "size 0"),
    (b"\x00\x00\x00", "8-byte box header"),
])
def test_size_lies_are_refused_naming_box_and_offset(data, why):
    with pytest.raises(BoxOutOfBounds, match=why) as err:
        read_header(_reader(data), 0, len(data), "")
    assert err.value.offset == 0


def test_a_child_past_its_parent_is_refused():
    inner = struct.pack(">I4s", 40, b"free")
    data = box("moov", inner + b"x" * 8) + b"y" * 40
    outer = read_header(_reader(data), 0, len(data), "")
    with pytest.raises(BoxOutOfBounds, match="past the end of its parent") as err:
        walk(_reader(data), outer, 0, BoxCounter(DEFAULT_LIMITS))
    assert err.value.box == "moov/free" and err.value.offset == 8


def test_depth_bomb_is_refused_at_the_limit():
    data = b"payload"
    for _ in range(DEFAULT_LIMITS.max_box_depth + 5):
        data = box("udta", data) if len(data) != 7 else box("free", data)
    top = read_header(_reader(data), 0, len(data), "")
    with pytest.raises(LimitExceeded, match="max_box_depth") as err:
        walk(_reader(data), top, 0, BoxCounter(DEFAULT_LIMITS))
    assert "udta/udta" in str(err.value)


def test_box_count_is_bounded():
    data = box("moov", box("free") * 50)
    top = read_header(_reader(data), 0, len(data), "")
    with pytest.raises(LimitExceeded, match="max_boxes"):
        walk(_reader(data), top, 0, BoxCounter(DEFAULT_LIMITS.with_(max_boxes=10)))


def test_output_is_deterministic():
    assert box("meta", full_box("hdlr", 0, 0, b"x")) == box("meta", full_box("hdlr", 0, 0, b"x"))
