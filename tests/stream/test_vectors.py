"""The shared byte-exact vectors (../shared/vectors): decode, re-encode, refuse at the right offset."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from arfsec.errors import StreamError
from arfsec.stream import (
    ConfigUnit,
    UnknownUnit,
    decode_stream,
    decode_track,
    decode_unit,
    encode_stream,
    encode_unit,
    unit_to_json,
    units_from_json,
)
from tests.stream.helpers import assert_agree, live_units

GOOD = [
    "config.aau",
    "blendshape_conf.aau",
    "blendshape.aau",
    "joint.aau",
    "joint_velocity.aau",
    "landmark_2d.aau",
    "landmark_3d_vel_conf.aau",
    "texture.aau",
]
# Every bad file starts with the 49-byte CONFIG unit of config.aau (5-byte header + 44-byte
# payload: u32 ts, u8 len 35, 35 profile bytes, f32 timescale) unless noted. Offsets count from
# the start of the file; the expected value is the first byte of the field at fault.
BAD = {
    # 49 + 3 bytes: `02 00 00` is the start of a 5-byte header that never completes; the
    # incomplete unit begins right after the CONFIG, at 49.
    "bad_truncated_header.aau": (49, "inside a unit header"),
    # The unit at 49 declares length 0x3e8 = 1000 but only 64 - 54 = 10 bytes follow. The unit
    # that is cut short starts at 49 (its length field is at 50; the message says so). The live
    # parser can only learn the stream ended at close(), and reports where the unit began:
    # both decoders give the same offset.
    "bad_length_past_end.aau": (49, "declares 1000 payload bytes"),
    # Blendshape at 49, length 15: head at 54 = ts(54..57) set(58..59) flags(60)
    # count_minus1(61..62) = 9, so 10 entries x 6 B = 60 B, but the payload has 15 - 9 = 6.
    # The count field, at 61, is what overflows the declared length.
    "bad_count_overflows_payload.aau": (61, "count 10 needs a 69-byte payload"),
    # The file starts with a blendshape unit; the CONFIG comes second. The misplaced unit is at 0.
    "bad_sample_before_config.aau": (0, "before the CONFIG"),
    # Units at 49 (ts 0x32 = 50) and 69 (ts 0x31 = 49), both blendshape set 0, so the same
    # track: the second unit's timestamp field, at 69 + 5 = 74, goes backwards.
    "bad_timestamp_decreases.aau": (74, "timestamp 49 is below the previous 50"),
    # Blendshape at 49: head 54..62, entry 0 = index at 63..64, weight 0x7fc00000 (NaN) at 65.
    "bad_nan_weight.aau": (65, "weight is nan"),
}


@pytest.fixture
def vectors(vectors_dir: Path) -> dict[str, dict[str, Any]]:
    items = json.loads((vectors_dir / "vectors.json").read_text())
    return {v["file"]: v for v in items}


@pytest.mark.parametrize("name", GOOD)
def test_vector_decodes_to_its_value(vectors_dir: Path, vectors: dict[str, Any], name: str) -> None:
    data = (vectors_dir / name).read_bytes()
    assert len(data) == vectors[name]["size"]
    result = decode_stream(data)
    assert unit_to_json(result.units[-1]) == vectors[name]["decoded"]
    assert isinstance(result.units[0], ConfigUnit)
    assert result.skipped == [] and result.warnings == []
    assert_agree(data)


@pytest.mark.parametrize("name", GOOD)
def test_vector_reencodes_byte_exactly(vectors_dir: Path, vectors: dict[str, Any], name: str) -> None:
    data = (vectors_dir / name).read_bytes()
    units = decode_stream(data).units
    assert encode_stream(units) == data
    assert encode_unit(units[-1]).hex() == vectors[name]["unit_hex"]
    # The unit alone, and its JSON form, give the same bytes back.
    unit_bytes = bytes.fromhex(vectors[name]["unit_hex"])
    assert encode_unit(decode_unit(unit_bytes)) == unit_bytes
    assert encode_stream(units_from_json([vectors[name]["decoded"]])) == unit_bytes


def test_unknown_type_17_is_skipped_and_reported(vectors_dir: Path, vectors: dict[str, Any]) -> None:
    data = (vectors_dir / "unknown_type_17.aau").read_bytes()
    expected = vectors["unknown_type_17.aau"]["decoded"]
    result = decode_stream(data)
    assert [type(u) for u in result.units] == [ConfigUnit]
    # Header byte 0x22 = 17 << 1 at offset 49, length 5, payload 00 01 02 03 04.
    assert result.skipped == [UnknownUnit(17, 49, bytes(range(5)))]
    js = unit_to_json(result.skipped[0])
    assert (js["type"], js["code"], js["length"]) == (
        expected["type"],
        expected["code"],
        expected["length"],
    )
    assert [(w.offset, w.unit) for w in result.warnings] == [(49, 1)]
    assert "unknown type 17" in result.warnings[0].message
    track = decode_track(data)
    assert track.skipped == result.skipped and track.skipped_units == [1]
    assert track.warnings == result.warnings
    assert live_units(data) == result.units
    # Kept on request, so the file re-encodes byte for byte.
    assert encode_stream(decode_stream(data, keep_unknown=True).units) == data
    assert encode_unit(decode_unit(bytes.fromhex(vectors["unknown_type_17.aau"]["unit_hex"]))) == (
        bytes.fromhex(vectors["unknown_type_17.aau"]["unit_hex"])
    )


def test_stream_all_is_the_units_in_order(vectors_dir: Path, vectors: dict[str, Any]) -> None:
    data = (vectors_dir / "stream_all.aau").read_bytes()
    assert len(data) == vectors["stream_all.aau"]["size"]
    result = decode_stream(data)
    expected = [vectors["config.aau"]["decoded"]] + [vectors[n]["decoded"] for n in GOOD[1:]]
    assert [unit_to_json(u) for u in result.units] == expected
    assert [(s.type_code, s.offset) for s in result.skipped] == [(17, 495)]
    assert_agree(data)
    assert encode_stream(decode_stream(data, keep_unknown=True).units) == data
    track = decode_track(data)
    assert track.profile == "urn:mpeg:avatar:animation:body:2024" and track.timescale == 30.0
    assert track.joint.timestamps.tolist() == [35, 36]
    assert [(r.set_id, r.count) for r in track.joint.runs] == [(0, 2), (1, 1)]
    assert track.landmark.times.tolist() == [37 / 30, 38 / 30]


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_vector_refused_at_offset(vectors_dir: Path, name: str) -> None:
    data = (vectors_dir / name).read_bytes()
    offset, words = BAD[name]
    with pytest.raises(StreamError) as info:
        decode_stream(data)
    assert info.value.offset == offset
    assert words in info.value.message
    # Batch, live (whole, byte by byte, odd chunks) all refuse identically.
    error = assert_agree(data)
    assert error[:2] == ("StreamError", offset)
