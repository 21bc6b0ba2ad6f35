"""A later CONFIG that changes the stream: strict refuses, lenient follows libarf (first governs)."""

from __future__ import annotations

import pytest

from arfsec.errors import StreamError
from arfsec.stream import (
    BlendshapeUnit,
    ConfigUnit,
    StreamConstraints,
    decode_stream,
    decode_track,
    encode_stream,
)

FIRST = ConfigUnit(0, "arf-face-v1", 30.0)
SETS = {("blendshape", 0): 2}


def _stream(later: ConfigUnit) -> bytes:
    return encode_stream([FIRST, BlendshapeUnit(0, 0, [0, 1], [0.5, 1.0]), later,
                          BlendshapeUnit(1, 0, [0, 1], [0.25, 0.75])])


@pytest.mark.parametrize("later", [ConfigUnit(0, "arf-face-v1", 60.0), ConfigUnit(0, "arf-body-v1", 30.0)],
                         ids=["timescale", "profile"])
def test_lenient_reading_keeps_the_first_config(later: ConfigUnit) -> None:
    data = _stream(later)
    lenient = StreamConstraints(SETS, strict=False)
    result = decode_stream(data, constraints=lenient)
    configs = [u for u in result.units if isinstance(u, ConfigUnit)]
    assert configs == [FIRST, FIRST] and result.config == FIRST
    w = [w for w in result.warnings if w.code == "later_config"]
    assert len(w) == 1 and "the first CONFIG governs" in w[0].message and w[0].unit == 2
    track = decode_track(data, constraints=lenient)  # the batch decoder agrees
    assert track.config == FIRST and track.configs == [FIRST, FIRST]
    assert [x.offset for x in track.warnings if x.code == "later_config"] == [w[0].offset]
    assert track.blendshape.timestamps.tolist() == [0, 1]


@pytest.mark.parametrize("constraints", [None, StreamConstraints(SETS, strict=True)], ids=["none", "strict"])
def test_strict_reading_refuses_a_changed_config(constraints: StreamConstraints | None) -> None:
    data = _stream(ConfigUnit(0, "arf-face-v1", 60.0))
    for decode in (decode_stream, decode_track):
        with pytest.raises(StreamError, match="changes the timescale"):
            decode(data, constraints=constraints)  # type: ignore[operator]


def test_reserved_header_bit_is_a_coded_warning() -> None:
    data = bytearray(_stream(FIRST))
    data[0] |= 1
    result = decode_stream(bytes(data), constraints=StreamConstraints(SETS, strict=True))
    assert [w.code for w in result.warnings] == ["reserved_header"]
