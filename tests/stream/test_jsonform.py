"""JSON form: the vectors.json `decoded` shape, exact float32 values, strict input."""

from __future__ import annotations

import json

import pytest

from arfsec.stream import (
    BlendshapeUnit,
    LandmarkUnit,
    UnknownUnit,
    encode_stream,
    unit_from_json,
    unit_to_json,
    units_from_json,
    units_to_json,
)
from tests.stream.helpers import CONFIG, every_shape


def test_round_trip_every_shape() -> None:
    units = [CONFIG, *every_shape(), UnknownUnit(17, 3, b"\x01\x02")]
    js = units_to_json(units)
    again = units_from_json(json.loads(json.dumps(js)))
    assert again == units
    assert encode_stream(again) == encode_stream(units)


def test_floats_are_exact_float32_values() -> None:
    js = unit_to_json(BlendshapeUnit(33, 0, [9, 10], [0.5, 0.25], [0.9, 1.0]))
    assert js == {
        "type": "BLENDSHAPE",
        "timestamp": 33,
        "set": 0,
        "entries": [
            {"index": 9, "weight": 0.5, "confidence": 0.8999999761581421},
            {"index": 10, "weight": 0.25, "confidence": 1.0},
        ],
    }
    assert json.dumps(js["entries"][0]["confidence"]) == "0.8999999761581421"


def test_landmark_shape() -> None:
    js = unit_to_json(LandmarkUnit(38, 4, True, [5], [[0.5, 0.25, -2.0]], [0.125], [0.75]))
    assert js == {
        "type": "LANDMARK",
        "timestamp": 38,
        "set": 4,
        "is3d": True,
        "entries": [{"index": 5, "coord": [0.5, 0.25, -2.0], "velocity": 0.125, "confidence": 0.75}],
    }


@pytest.mark.parametrize(
    ("obj", "words"),
    [
        ({"type": "NOPE"}, "unknown unit type"),
        ({"type": "BLENDSHAPE", "timestamp": 1, "set": 0}, "missing key 'entries'"),
        ({"type": "BLENDSHAPE", "timestamp": 1, "set": 0, "entries": []}, "non-empty"),
        (
            {"type": "BLENDSHAPE", "timestamp": True, "set": 0, "entries": [{"index": 1, "weight": 1}]},
            "timestamp: expected an integer",
        ),
        (
            {
                "type": "BLENDSHAPE",
                "timestamp": 1,
                "set": 0,
                "entries": [{"index": 1, "weight": 1, "confidence": 1}, {"index": 2, "weight": 1}],
            },
            "present in some entries only",
        ),
        (
            {"type": "JOINT", "timestamp": 1, "set": 0, "entries": [{"index": 1, "matrix": [1] * 15}]},
            "list of 16 numbers",
        ),
        (
            {"type": "TEXTURE", "timestamp": 1, "set": 0, "entries": [{"index": 1, "weight": "x"}]},
            "expected a number",
        ),
        ({"type": "CONFIG", "timestamp": 0, "profile": "p", "timescale": 0}, "timescale"),
        ({"type": "CONFIG", "timestamp": 0, "profile": "p", "timescale": 1, "x": 1}, "unexpected"),
        ({"type": "UNKNOWN", "code": 17, "length": 5}, "payload"),
        ({"type": "UNKNOWN", "code": 17, "length": 5, "payload": "00"}, "length"),
    ],
)
def test_bad_json_names_the_path(obj: dict[str, object], words: str) -> None:
    with pytest.raises(ValueError, match=words) as info:
        units_from_json([obj])
    assert str(info.value).startswith("$[0]")


def test_unit_from_json_default_path() -> None:
    with pytest.raises(ValueError, match=r"^\$: expected an object"):
        unit_from_json([])
