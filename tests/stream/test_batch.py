"""decode_track: column layout, the vectorised paths, and agreement with decode_stream."""

from __future__ import annotations

import numpy as np
import pytest

from arfsec.errors import StreamError
from arfsec.stream import (
    BlendshapeUnit,
    JointRun,
    LandmarkRun,
    Unit,
    WeightRun,
    decode_stream,
    decode_track,
    encode_stream,
    encode_unit,
)
from tests.stream.helpers import CONFIG, assert_agree, blend, joint, landmark, texture


def test_homogeneous_track_is_one_run() -> None:
    units = [CONFIG] + [blend(t, n=52, seed=t) for t in range(300)]
    data = encode_stream(units)
    track = decode_track(data)
    bs = track.blendshape
    assert len(bs) == 300 and len(bs.runs) == 1
    run = bs.runs[0]
    assert isinstance(run, WeightRun) and run.count == 52 and run.confidences is None
    assert run.weights.shape == (300, 52) and run.indices.shape == (300, 52)
    assert run.weights.dtype == np.float32 and run.weights.dtype.isnative
    u18 = units[18]
    assert isinstance(u18, BlendshapeUnit) and np.array_equal(run.weights[17], u18.weights)
    assert bs.times.tolist() == [t / 30.0 for t in range(300)]
    assert bs.offsets[1] - bs.offsets[0] == len(encode_unit(units[1]))
    assert track.to_units() == units


def test_interleaved_track_splits_by_kind() -> None:
    units: list[Unit] = [CONFIG]
    for t in range(200):
        units += [blend(t, n=5, conf=True), joint(t, n=4, vel=t % 2 == 0), landmark(t, n=3)]
    data = encode_stream(units)
    track = decode_track(data)
    assert [len(track.kinds()[k]) for k in ("blendshape", "joint", "landmark", "texture")] == [
        200,
        200,
        200,
        0,
    ]
    # Joints alternate with and without velocities: two runs, rows interleaved.
    runs = [r for r in track.joint.runs if isinstance(r, JointRun)]
    assert len(runs) == len(track.joint.runs) == 2
    assert runs[0].rows.tolist() == list(range(0, 200, 2))
    assert runs[0].velocities is not None and runs[0].velocities.shape == (100, 4, 16)
    assert runs[1].velocities is None and runs[1].matrices.shape == (100, 4, 16)
    lm = track.landmark.runs[0]
    assert isinstance(lm, LandmarkRun) and lm.is_3d and lm.coords.shape == (200, 3, 3)
    assert track.to_units() == decode_stream(data).units == units


def test_several_sets_in_one_shape_group() -> None:
    units = [CONFIG] + [texture(t, set_id=t % 3) for t in range(30)]
    track = decode_track(encode_stream(units))
    assert [r.set_id for r in track.texture.runs] == [0, 1, 2]
    assert track.texture.runs[1].timestamps.tolist() == list(range(1, 30, 3))
    assert track.texture.set_ids.tolist() == [t % 3 for t in range(30)]
    assert track.to_units() == units


def test_irregular_stream_uses_the_gather_path() -> None:
    rng = np.random.default_rng(1)
    units: list[Unit] = [CONFIG]
    for t in range(400):
        kind = rng.integers(0, 4)
        choices: list[Unit] = [blend(t, n=2), joint(t, n=1), landmark(t, n=int(rng.integers(1, 3))), texture(t)]
        units.append(choices[kind])
    data = encode_stream(units)
    assert decode_track(data).to_units() == units
    assert_agree(data)


@pytest.mark.parametrize("gather_bytes", [1, 100, 4096])
def test_the_gather_path_is_the_same_in_any_chunks(monkeypatch: pytest.MonkeyPatch, gather_bytes: int) -> None:
    """Irregular groups are gathered whole units at a time, `_GATHER_BYTES` of them per step
    (one unit when a unit is larger): every chunking gives the reference's units, and a bad
    value in a late chunk is found at its offset."""
    from arfsec.stream import batch

    rng = np.random.default_rng(2)
    units: list[Unit] = [CONFIG]
    for t in range(300):
        choices: list[Unit] = [blend(t, n=3, conf=True), joint(t, n=2, vel=t % 2 == 0), landmark(t, n=2)]
        units.append(choices[int(rng.integers(0, 3))])
    data = encode_stream(units)
    monkeypatch.setattr(batch, "_GATHER_BYTES", gather_bytes)
    assert decode_track(data).to_units() == decode_stream(data).units == units
    assert_agree(data)
    late = next(i for i in range(len(units) - 1, 0, -1) if isinstance(units[i], BlendshapeUnit))
    bad = bytearray(data)
    at = sum(len(encode_unit(u)) for u in units[:late]) + 5 + 9 + 2  # its first weight
    bad[at:at + 4] = np.array([np.nan], dtype=">f4").tobytes()
    with pytest.raises(StreamError) as info:
        decode_track(bytes(bad))
    assert (info.value.offset, info.value.unit) == (at, late)
    assert_agree(bytes(bad))


def test_run_break_inside_a_probed_region() -> None:
    # 200 equal units, then one with a different count, then 200 more: the probe must stop at
    # the odd unit, and a decrease after it must still be found at its exact offset.
    units = [CONFIG] + [blend(t, n=4) for t in range(200)] + [blend(200, n=5)]
    units += [blend(t, n=4) for t in range(201, 400)]
    data = encode_stream(units)
    assert decode_track(data).to_units() == units
    bad = [*units[:300], blend(10, n=4), *units[300:]]
    data = encode_stream(bad)
    with pytest.raises(StreamError) as info:
        decode_track(data)
    at = sum(len(encode_unit(u)) for u in bad[:300])
    assert info.value.offset == at + 5 and info.value.unit == 300
    assert_agree(data)


def test_errors_deep_in_a_run_match_the_reference() -> None:
    units = [CONFIG] + [blend(t, n=8) for t in range(500)]
    data = bytearray(encode_stream(units))
    size = len(encode_unit(units[1]))
    at = 49 + 321 * size + 14 + 3 * 6 + 2  # weight of entry 3 in the unit at position 322
    data[at : at + 4] = b"\x7f\x80\x00\x00"  # +inf
    with pytest.raises(StreamError) as info:
        decode_track(bytes(data))
    assert info.value.offset == at and info.value.unit == 322
    assert_agree(bytes(data))


def test_earlier_value_error_beats_later_framing_error() -> None:
    units = [CONFIG] + [blend(t) for t in range(10)]
    data = bytearray(encode_stream(units))
    data[49 + 14 + 2 : 49 + 14 + 6] = b"\x7f\xc0\x00\x00"  # NaN in the first sample
    with pytest.raises(StreamError) as info:
        decode_track(bytes(data[:-3]))  # and a truncated last unit
    assert info.value.offset == 49 + 16
    assert_agree(bytes(data[:-3]))
