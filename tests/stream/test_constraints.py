"""Validation against an avatar described by StreamConstraints: strict errors, lenient warnings."""

from __future__ import annotations

import pytest

from arfsec.errors import StreamError
from arfsec.stream import (
    BlendshapeUnit,
    LandmarkUnit,
    LiveParser,
    StreamConstraints,
    Unit,
    decode_stream,
    decode_track,
    encode_stream,
)
from tests.stream.helpers import CONFIG, assert_agree, blend, joint, texture

AVATAR = {("blendshape", 0): 52, ("joint", 0): 65, ("landmark", 0): 68, ("texture", 0): 2}
STRICT = StreamConstraints(AVATAR)
LENIENT = StreamConstraints(AVATAR, strict=False)
# Offsets: CONFIG is 49 bytes, so the first sample's header is at 49, its set id at 49 + 9 and
# its entries from 49 + 14; blendshape entries are 6 bytes.


def test_valid_stream_passes() -> None:
    data = encode_stream([CONFIG, blend(1, n=52), joint(1, n=3), texture(1)])
    result = decode_stream(data, constraints=STRICT)
    assert result.warnings == []
    assert_agree(data, STRICT)


def test_unknown_set_id() -> None:
    data = encode_stream([CONFIG, blend(1, set_id=7)])
    with pytest.raises(StreamError) as info:
        decode_stream(data, constraints=STRICT)
    assert info.value.offset == 49 + 9 and "blendshape set 7 is not in the avatar" in str(info.value)
    assert assert_agree(data, STRICT)[:2] == ("StreamError", 58)
    result = decode_stream(data, constraints=LENIENT)
    assert [(w.offset, w.unit) for w in result.warnings] == [(58, 1)]
    assert result.units[1] == blend(1, set_id=7)  # kept as decoded, for the caller to ignore
    assert decode_track(data, constraints=LENIENT).warnings == result.warnings


def test_index_out_of_range() -> None:
    unit = BlendshapeUnit(1, 0, [3, 52, 60, 51], [0.1, 0.2, 0.3, 0.4])
    data = encode_stream([CONFIG, unit])
    with pytest.raises(StreamError) as info:
        decode_stream(data, constraints=STRICT)
    # Entry 1 (index 52 >= 52) starts at 49 + 14 + 6.
    assert info.value.offset == 69
    assert "index 52 out of range for set 0 of 52 (and 1 more" in str(info.value)
    assert_agree(data, STRICT)
    result = decode_stream(data, constraints=LENIENT)
    assert [w.offset for w in result.warnings] == [69]
    assert decode_track(data, constraints=LENIENT).warnings == result.warnings
    assert_agree(data, LENIENT)


def test_lenient_warnings_match_across_decoders() -> None:
    lm = LandmarkUnit(2, 0, False, [67, 68], [[0, 0], [1, 1]])
    units: list[Unit] = [CONFIG, *(blend(t, set_id=t % 2, n=3) for t in range(100)), lm, texture(3, n=3)]
    data = encode_stream(units)
    stream = decode_stream(data, constraints=LENIENT)
    track = decode_track(data, constraints=LENIENT)
    p = LiveParser(LENIENT)
    p.feed(data)
    p.close()
    assert len(stream.warnings) == 52  # 50 units of set 1, one landmark, one texture
    assert track.warnings == stream.warnings == p.warnings
    assert track.to_units() == stream.units == units


def test_constraints_are_checked_on_construction() -> None:
    with pytest.raises(ValueError):
        StreamConstraints({("face", 0): 3})
    with pytest.raises(ValueError):
        StreamConstraints({("joint", 0): -1})
    assert STRICT.count("joint", 0) == 65 and STRICT.count("joint", 1) is None
