"""Property tests: every decoder agrees with the reference on random and on corrupted streams.

Values come from a numpy generator seeded by hypothesis (fast to build, still shrinkable by
seed); float bits are random, so subnormals, -0.0 and huge finite values all appear.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from arfsec.stream import (
    BlendshapeUnit,
    ConfigUnit,
    JointUnit,
    LandmarkUnit,
    StreamConstraints,
    TextureUnit,
    Unit,
    UnknownUnit,
    decode_stream,
    decode_track,
    encode_stream,
)
from tests._hypothesis import examples
from tests.stream.helpers import assert_agree, live_units

FAST = settings(max_examples=examples(120), deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _floats(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    bits = rng.integers(0, 2**32, size=shape, dtype=np.uint64).astype(np.uint32)
    x = bits.view(np.float32)
    return np.where(np.isfinite(x), x, np.float32(0.5)).astype(np.float32)


# A shape: (type, flags-ish options, count, set id); values are drawn per unit from a seed.
Shape = tuple[int, bool, bool, bool, int, int]
shapes = st.tuples(
    st.integers(1, 5),  # 1..4 sample types, 5 = an unknown unit
    st.booleans(),
    st.booleans(),
    st.booleans(),
    st.integers(1, 4),
    st.integers(0, 2),
)


def _unit(shape: Shape, ts: int, rng: np.random.Generator) -> Unit:
    code, a, b, c, n, sid = shape
    idx = rng.integers(0, 80, size=n)
    if code in (1, 4):
        cls = BlendshapeUnit if code == 1 else TextureUnit
        return cls(ts, sid, idx, _floats(rng, (n,)), _floats(rng, (n,)) if a else None)
    if code == 2:
        return JointUnit(ts, sid, idx, _floats(rng, (n, 16)), _floats(rng, (n, 16)) if a else None)
    if code == 3:
        dims = 3 if c else 2
        return LandmarkUnit(
            ts,
            sid,
            c,
            idx,
            _floats(rng, (n, dims)),
            _floats(rng, (n,)) if a else None,
            _floats(rng, (n,)) if b else None,
        )
    return UnknownUnit(5 + sid * 40, -1, rng.bytes(n * 3))


@st.composite
def streams(draw: st.DrawFn) -> tuple[list[Unit], bytes]:
    """CONFIG, then either random units or a repeated period of shapes (the probe's case)."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    config = ConfigUnit(0, draw(st.sampled_from(["p", "urn:mpeg:x", "é"])), draw(st.sampled_from([30.0, 90.0, 1e-3])))
    if draw(st.booleans()):
        seq = draw(st.lists(shapes, min_size=0, max_size=30))
    else:
        period = draw(st.lists(shapes, min_size=1, max_size=4))
        seq = period * draw(st.integers(2, 150))
        seq += draw(st.lists(shapes, max_size=3))
    units: list[Unit] = [config]
    ts = 0
    for k, shape in enumerate(seq):
        ts += int(rng.integers(0, 3))
        units.append(_unit(shape, ts, rng))
        if draw(st.integers(0, 40)) == 0 and k:
            units.append(config)  # an identical repeat is allowed anywhere
    return units, encode_stream(units)


@FAST
@given(streams(), st.lists(st.integers(1, 300), min_size=1, max_size=8))
def test_valid_streams_agree_everywhere(stream: tuple[list[Unit], bytes], sizes: list[int]) -> None:
    units, data = stream
    kept = decode_stream(data, keep_unknown=True).units
    assert [type(u) for u in kept] == [type(u) for u in units]
    assert encode_stream(kept) == data
    expected = [u for u in kept if not isinstance(u, UnknownUnit)]
    assert decode_stream(data).units == expected
    assert decode_track(data).to_units() == expected
    assert decode_track(data).to_units(keep_unknown=True) == kept
    assert live_units(data, sizes) == expected
    if len(data) < 20_000:
        assert live_units(data, [1]) == expected


@FAST
@given(
    streams(),
    st.lists(st.tuples(st.integers(0, 2**31), st.integers(0, 255), st.sampled_from("sit")), max_size=3),
    st.sampled_from([None, True, False]),
)
def test_corrupted_streams_fail_alike(
    stream: tuple[list[Unit], bytes],
    edits: list[tuple[int, int, str]],
    strict: bool | None,
) -> None:
    """Set, insert or truncate at random: same units or same error class, offset and message."""
    _, data = stream
    buf = bytearray(data)
    for where, value, op in edits:
        if not buf:
            break
        at = where % len(buf)
        if op == "s":
            buf[at] = value
        elif op == "i":
            buf.insert(at, value)
        else:
            del buf[at:]
    constraints = None
    if strict is not None:
        sets = {(k, s): 40 for k in ("blendshape", "joint", "landmark", "texture") for s in (0, 1)}
        constraints = StreamConstraints(sets, strict=strict)
    assert_agree(bytes(buf), constraints)
