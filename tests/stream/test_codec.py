"""Encoder and reference decoder on units built here (no ../shared needed).

Most streams below start with `SHORT`, a 15-byte CONFIG (profile "p"): header 0..4, ts 5..8,
profile length 9, profile 10, timescale 11..14. A sample right after it therefore has its
header at 15, timestamp 20..23, set id 24..25, flags 26, count_minus1 27..28, entries from 29.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest

from arfsec.errors import LimitExceeded, StreamError
from arfsec.limits import DEFAULT_LIMITS
from arfsec.stream import (
    BlendshapeUnit,
    ConfigUnit,
    JointUnit,
    LandmarkUnit,
    TextureUnit,
    UnknownUnit,
    decode_stream,
    decode_track,
    decode_unit,
    encode_stream,
    encode_unit,
)
from tests.stream.helpers import (
    CONFIG,
    assert_agree,
    blend,
    every_shape,
    eye,
    f32,
    joint,
    landmark,
)

SHORT = ConfigUnit(0, "p", 30.0)
SHORT_BYTES = encode_unit(SHORT)
SAMPLE_AT = 15
ENTRIES_AT = 29


def config_bytes(payload: bytes) -> bytes:
    return bytes([0]) + len(payload).to_bytes(4, "big") + payload


def refused(data: bytes, offset: int, words: str) -> StreamError:
    """decode_stream refuses at `offset`, and every other decoder agrees."""
    with pytest.raises(StreamError) as info:
        decode_stream(data)
    assert info.value.offset == offset, info.value
    assert words in info.value.message
    assert assert_agree(data)[:2] == ("StreamError", offset)
    return info.value


# --- round trips --------------------------------------------------------------------------------
def test_every_type_and_flag_round_trips() -> None:
    units = [CONFIG, *every_shape()]
    data = encode_stream(units)
    assert decode_stream(data).units == units
    assert encode_stream(decode_stream(data).units) == data
    assert assert_agree(data) == units


def test_known_bytes_of_the_research_example() -> None:
    # ARF-RESEARCH.md 4.5: BLENDSHAPE ts=33 set=0 confidence, (9: 0.5/0.9), (10: 0.25/1.0).
    unit = BlendshapeUnit(33, 0, [9, 10], [0.5, 0.25], [0.9, 1.0])
    assert encode_unit(unit).hex() == (
        "020000001d00000021000080000100093f0000003f666666000a3e8000003f800000"
    )
    config = ConfigUnit(0, "arf-body-v1", 30.0)
    assert encode_unit(config).hex() == "0000000014000000000b6172662d626f64792d763141f00000"
    j = JointUnit(33, 0, [3], eye(1))
    assert len(encode_unit(j)) == 80 and encode_unit(j)[:5].hex() == "040000004b"


def test_decoded_arrays_are_native_and_detached() -> None:
    data = encode_stream([SHORT, joint(1, n=3, vel=True), landmark(2, conf=True)])
    j, lm = decode_stream(data).units[1:]
    assert isinstance(j, JointUnit) and isinstance(lm, LandmarkUnit)
    for arr in (j.indices, j.matrices, j.velocities, lm.coords, lm.confidences):
        assert arr is not None and arr.dtype.isnative and arr.flags.owndata
    assert j.matrices.shape == (3, 16) and lm.coords.shape == (2, 3)


def test_empty_stream_is_empty() -> None:
    result = decode_stream(b"")
    assert result.units == [] and result.config is None
    assert decode_track(b"").config is None


def test_buffer_types_accepted() -> None:
    data = encode_stream([SHORT, blend(1)])
    assert decode_stream(bytearray(data)).units == decode_stream(memoryview(data)).units


def test_decode_unit_needs_exactly_one_unit() -> None:
    b = encode_unit(blend(3))
    assert decode_unit(b) == blend(3)  # no CONFIG needed for a lone unit
    with pytest.raises(StreamError) as info:
        decode_unit(b + b"\x00")
    assert info.value.offset == len(b)  # the first byte after the unit
    with pytest.raises(StreamError):
        decode_unit(b[:-1])
    assert decode_unit(bytes([0x7F << 1, 0, 0, 0, 1, 9])) == UnknownUnit(0x7F, 0, b"\x09")


# --- CONFIG -------------------------------------------------------------------------------------
def test_profile_must_be_utf8() -> None:
    ts = struct.pack(">f", 30.0)
    # payload: ts(5..8) len(9)=2 profile(10..11) = 'a', 0xff; the bad byte is at 11.
    refused(config_bytes(b"\0\0\0\0\x02a\xff" + ts), 11, "not UTF-8")


@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf")])
def test_timescale_must_be_finite_and_positive(value: float) -> None:
    # Profile "p" (10), so the timescale field starts at 11.
    refused(config_bytes(b"\0\0\0\0\x01p" + struct.pack(">f", value)), 11, "timescale")


def test_config_framing_errors() -> None:
    # 3-byte payload cannot hold ts + profile length: blamed on the length field at 1.
    refused(config_bytes(b"\0\0\0"), 1, "cannot hold")
    # Profile length 10 (at 9) in a 10-byte payload leaves no room for the timescale.
    refused(config_bytes(b"\0\0\0\0\x0a" + b"x" * 5), 9, "no room")
    # One byte too many: the leftover byte is at 5 + 10 = 15.
    refused(config_bytes(SHORT_BYTES[5:] + b"\0"), 15, "left over")


def test_repeated_config_must_match() -> None:
    same = encode_stream([SHORT, blend(1), SHORT, blend(2)])
    assert [type(u) for u in decode_stream(same).units] == [
        ConfigUnit,
        BlendshapeUnit,
        ConfigUnit,
        BlendshapeUnit,
    ]
    assert decode_track(same).config_units == [0, 2]
    assert_agree(same)
    # Second CONFIG at 15 + 32 = 47 (a 3-entry blendshape unit is 5 + 9 + 3 x 6 bytes); its
    # timescale is at +11 and its profile length at +9, as in SHORT.
    other_scale = encode_stream([SHORT, blend(1), ConfigUnit(0, "p", 60.0)])
    refused(other_scale, 47 + 11, "changes the timescale")
    other_profile = encode_stream([SHORT, blend(1), ConfigUnit(0, "q", 30.0)])
    refused(other_profile, 47 + 9, "changes the profile")


# --- samples ------------------------------------------------------------------------------------
def test_short_sample_head_blamed_on_length() -> None:
    data = SHORT_BYTES + bytes([0x02, 0, 0, 0, 4]) + b"\0" * 4
    refused(data, SAMPLE_AT + 1, "cannot hold the 9-byte sample head")


def test_leftover_bytes_after_entries() -> None:
    unit = bytearray(encode_unit(blend(1, n=2)))  # 9 + 2 x 6 = 21-byte payload
    unit[1:5] = (22).to_bytes(4, "big")
    # The extra byte follows the 21-byte payload: 15 + 5 + 21 = 41.
    refused(SHORT_BYTES + bytes(unit) + b"\0", SAMPLE_AT + 5 + 21, "left over")


def test_nan_in_matrix_located_exactly() -> None:
    m = eye(2)
    unit = bytearray(encode_unit(JointUnit(1, 0, [0, 1], m)))
    # Entry 1 starts at 14 + 66 within the unit; its matrix at +2; element 5 at +5 x 4.
    at = 14 + 66 + 2 + 5 * 4
    unit[at : at + 4] = struct.pack(">f", float("nan"))
    refused(SHORT_BYTES + bytes(unit), SAMPLE_AT + at, "matrix is nan")


def test_inf_in_landmark_confidence_located_exactly() -> None:
    unit = bytearray(encode_unit(landmark(1, n=2, is_3d=True, vel=True, conf=True)))
    # Entry = index 2 + coord 12 + velocity 4 + confidence 4 = 22 B; entry 1 confidence at +18.
    at = 14 + 22 + 18
    unit[at : at + 4] = struct.pack(">f", float("-inf"))
    refused(SHORT_BYTES + bytes(unit), SAMPLE_AT + at, "confidence is -inf")


def test_first_nonfinite_in_byte_order_across_fields() -> None:
    unit = bytearray(encode_unit(blend(1, n=3, conf=True)))
    # Entries are 10 B (index, weight, confidence). Poison entry 2's weight and entry 1's
    # confidence: entry 1's confidence (14 + 10 + 6) comes first in the stream.
    unit[14 + 20 + 2 : 14 + 20 + 6] = struct.pack(">f", float("nan"))
    unit[14 + 10 + 6 : 14 + 10 + 10] = struct.pack(">f", float("nan"))
    refused(SHORT_BYTES + bytes(unit), SAMPLE_AT + 14 + 16, "confidence is nan")


def test_timestamps_are_checked_per_type_and_set() -> None:
    ok = encode_stream(
        [
            SHORT,
            blend(5, set_id=0),
            blend(3, set_id=1),  # another set: its own track
            joint(1, set_id=0),  # another type: its own track
            blend(5, set_id=0),  # equal is not a decrease
            landmark(0),
        ]
    )
    assert len(assert_agree(ok)) == 6
    bad = encode_stream([SHORT, blend(5), joint(9), blend(4)])
    # blend(3 entries) = 32 B, joint(2 entries) = 5 + 9 + 132 = 146 B: third unit at 15+32+146.
    refused(bad, 15 + 32 + 146 + 5, "timestamp 4 is below the previous 5")


def test_reserved_bits_are_warned_not_refused() -> None:
    unit = bytearray(encode_unit(blend(1)))
    unit[0] |= 0x01  # reserved header bit
    unit[11] |= 0x01  # reserved flags bit (flags at 5 + 6)
    data = SHORT_BYTES + bytes(unit)
    result = decode_stream(data)
    assert result.units[1] == blend(1)
    assert [(w.offset, w.unit) for w in result.warnings] == [(15, 1), (15 + 11, 1)]
    assert "reserved bit" in result.warnings[0].message
    assert "reserved bits 0x01" in result.warnings[1].message
    assert decode_track(data).warnings == result.warnings
    assert_agree(data)


def test_unknown_types_skipped_anywhere() -> None:
    u1 = UnknownUnit(100, -1, b"abc")
    data = encode_stream([u1, SHORT, blend(1), UnknownUnit(5, -1, b"")])
    result = decode_stream(data)
    assert [type(u) for u in result.units] == [ConfigUnit, BlendshapeUnit]
    assert [(s.type_code, s.offset, s.payload) for s in result.skipped] == [
        (100, 0, b"abc"),
        (5, 8 + 15 + 32, b""),
    ]
    kept = decode_stream(data, keep_unknown=True).units
    assert encode_stream(kept) == data
    assert decode_track(data).to_units(keep_unknown=True) == kept
    assert_agree(data)


# --- limits -------------------------------------------------------------------------------------
def test_declared_length_over_limit() -> None:
    limits = DEFAULT_LIMITS.with_(max_aau_payload=20)
    data = encode_stream([SHORT, blend(1, n=3)])  # blendshape payload 27 > 20
    for decode in (decode_stream, decode_track):
        with pytest.raises(LimitExceeded) as info:
            decode(data, limits=limits)
        assert info.value.limit == "max_aau_payload" and info.value.value == 27
        assert "byte offset 16" in str(info.value)  # the length field of the unit at 15
    with pytest.raises(LimitExceeded):
        encode_unit(blend(1, n=3), limits=limits)


def test_unit_count_limit() -> None:
    limits = DEFAULT_LIMITS.with_(max_aau_units=10)
    data = encode_stream([SHORT] + [blend(t) for t in range(10)])  # 11 units
    for decode in (decode_stream, decode_track):
        with pytest.raises(LimitExceeded) as info:
            decode(data, limits=limits)
        assert info.value.limit == "max_aau_units"
    assert len(decode_track(data[:-32], limits=limits).blendshape) == 9


# --- unit construction --------------------------------------------------------------------------
def test_units_validate_on_construction() -> None:
    with pytest.raises(ValueError, match=r"1\.\.65536"):
        BlendshapeUnit(0, 0, [], [])
    with pytest.raises(ValueError, match="shape"):
        BlendshapeUnit(0, 0, [1, 2], [0.5])
    with pytest.raises(ValueError, match="finite"):
        BlendshapeUnit(0, 0, [1], [float("nan")])
    with pytest.raises(ValueError, match="finite"):
        TextureUnit(0, 0, [1], [1e39])  # overflows float32
    with pytest.raises(ValueError, match="uint16"):
        BlendshapeUnit(0, 0, [70000], [0.5])
    with pytest.raises(ValueError, match="outside"):
        BlendshapeUnit(2**32, 0, [1], [0.5])
    with pytest.raises(TypeError):
        BlendshapeUnit(True, 0, [1], [0.5])
    with pytest.raises(ValueError, match="shape"):
        JointUnit(0, 0, [1], np.zeros((1, 12)))
    with pytest.raises(ValueError, match="shape"):
        LandmarkUnit(0, 0, False, [1], np.zeros((1, 3)))
    with pytest.raises(ValueError, match="timescale"):
        ConfigUnit(0, "p", 0.0)
    with pytest.raises(ValueError, match="255"):
        ConfigUnit(0, "é" * 128, 30.0)
    with pytest.raises(ValueError, match="known type"):
        UnknownUnit(1, -1, b"")


def test_unit_equality_and_properties() -> None:
    a = BlendshapeUnit(1, 0, [1, 2], f32(0.5, 0.25), f32(1, 1))
    assert a == BlendshapeUnit(1, 0, np.array([1, 2], np.uint16), [0.5, 0.25], [1.0, 1.0])
    assert a != BlendshapeUnit(1, 0, [1, 2], [0.5, 0.25])
    assert a != TextureUnit(1, 0, [1, 2], [0.5, 0.25], [1.0, 1.0])
    assert (a.count, a.flags) == (2, 0x80)
    lm = landmark(0, is_3d=True, vel=True, conf=True)
    assert lm.flags == 0xE0
    with pytest.raises(TypeError):
        hash(a)
