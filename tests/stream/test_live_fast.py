"""The live parser's fast path against its reference path: same units (values, dtypes, layout),
same warnings, same errors at the same offsets, whatever the chunking."""

from __future__ import annotations

import struct
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from arfsec.errors import ArfError
from arfsec.stream import (
    BlendshapeUnit,
    JointUnit,
    LandmarkUnit,
    LiveParser,
    StreamConstraints,
    TextureUnit,
    encode_unit,
    layout,
)
from tests.stream.helpers import CONFIG
from tests.stream.test_properties import FAST, streams


def _unit_chunks(data: bytes) -> list[bytes]:
    chunks, pos = [], 0
    while pos + 5 <= len(data):
        end = pos + 5 + int.from_bytes(data[pos + 1 : pos + 5], "big")
        chunks.append(data[pos:end])
        pos = end
    if pos < len(data):
        chunks.append(data[pos:])
    return chunks


def _run(chunks: list[bytes], fast: bool, constraints: StreamConstraints | None) -> Any:
    p = LiveParser(constraints, report_cap=50)
    p.fast = fast
    got: list[Any] = []
    try:
        for c in chunks:
            got += p.feed(c)
        p.close()
        result: Any = "ok"
    except ArfError as e:
        result = (type(e).__name__, str(e))
    arrays = [(type(u).__name__, {k: (v.dtype.str, v.flags.c_contiguous, v.shape)
                                  for k in u.__slots__ if isinstance(v := getattr(u, k), np.ndarray)})
              for u in got]
    return got, arrays, result, [(w.offset, w.unit, w.message) for w in p.warnings], p.warning_count, p.offset


def _constraints(strict: bool | None) -> StreamConstraints | None:
    if strict is None:
        return None
    return StreamConstraints({(k, s): 40 for k in ("blendshape", "joint", "landmark", "texture") for s in (0, 1)},
                             strict=strict)


@FAST
@given(streams(),
       st.lists(st.tuples(st.integers(0, 2**31), st.integers(0, 255)), max_size=3),
       st.sampled_from([None, True, False]),
       st.sampled_from(["unit", "whole"]))
def test_fast_path_is_the_reference_path(stream, edits, strict, chunking) -> None:
    _, data = stream
    buf = bytearray(data)
    for where, value in edits:  # corrupt bytes: every check the fast path skips must fall back
        buf[where % len(buf)] = value
    chunks = _unit_chunks(bytes(buf)) if chunking == "unit" else [bytes(buf)]
    fast = _run(chunks, True, _constraints(strict))
    ref = _run(chunks, False, _constraints(strict))
    assert fast == ref


@pytest.mark.parametrize("bad", [np.inf, -np.inf, np.nan, 3.0e38, -3.0e38])
def test_non_finite_and_huge_values_take_the_reference_path(bad: float) -> None:
    mark = struct.pack(">f", 1.75)  # a placeholder the encoder accepts, then patched in the bytes
    w = np.array([0.5, 1.75, 0.25], np.float32)
    mats = np.tile(np.eye(4, dtype=np.float32).reshape(16), (2, 1))
    mats[1, 5] = 1.75
    coords = np.array([[0.0, 1.0, 1.75]], np.float32)
    for unit in (BlendshapeUnit(1, 0, [0, 1, 2], w), JointUnit(1, 0, [0, 1], mats),
                 LandmarkUnit(1, 0, True, [0], coords)):
        raw = encode_unit(unit)
        assert raw.count(mark) == 1
        chunks = [encode_unit(CONFIG), raw.replace(mark, struct.pack(">f", bad))]
        fast, ref = _run(chunks, True, None), _run(chunks, False, None)
        assert fast == ref
        assert (fast[2] == "ok") == bool(np.isfinite(bad))  # huge but finite is accepted, the rest refused


def test_a_repeated_index_list_is_still_checked_when_it_changes() -> None:
    constraints = StreamConstraints({("blendshape", 0): 3})
    p = LiveParser(constraints)
    p.feed(encode_unit(CONFIG))
    ok = encode_unit(BlendshapeUnit(1, 0, [0, 1, 2], np.zeros(3, np.float32)))
    assert len(p.feed(ok)) == 1 and len(p.feed(ok)) == 1
    with pytest.raises(ArfError, match="index 3 out of range for set 0 of 3") as e:
        p.feed(encode_unit(BlendshapeUnit(2, 0, [0, 3, 2], np.zeros(3, np.float32))))
    q = LiveParser(constraints)
    q.fast = False
    q.feed(encode_unit(CONFIG))
    q.feed(ok)
    q.feed(ok)
    with pytest.raises(ArfError) as f:
        q.feed(encode_unit(BlendshapeUnit(2, 0, [0, 3, 2], np.zeros(3, np.float32))))
    assert str(e.value) == str(f.value)


def _kinds() -> list[Any]:
    """A unit of every sample shape the fast path specialises or loops over."""
    w = np.linspace(0, 1, 5, dtype=np.float32)
    mats = np.tile(np.eye(4, dtype=np.float32).reshape(16), (3, 1))
    pts = np.arange(12, dtype=np.float32).reshape(4, 3)
    return [
        BlendshapeUnit(1, 0, range(5), w),
        BlendshapeUnit(1, 1, range(5), w, confidences=w[::-1].copy()),
        TextureUnit(1, 0, range(5), w),
        JointUnit(1, 0, range(3), mats),
        JointUnit(1, 1, range(3), mats, velocities=np.ones((3, 16), np.float32)),
        LandmarkUnit(1, 0, True, range(4), pts),
        LandmarkUnit(1, 1, False, range(4), pts[:, :2].copy()),
        LandmarkUnit(1, 2, True, range(4), pts, velocities=np.full(4, 2.0, np.float32),
                     confidences=np.full(4, 0.5, np.float32)),
    ]


@pytest.mark.parametrize("unit", _kinds(), ids=lambda u: f"{type(u).__name__}-{u.flags:#x}")
def test_every_sample_shape_takes_the_fast_path_and_matches_the_reference(unit: Any) -> None:
    raw = encode_unit(unit)
    p = LiveParser()
    p.feed(encode_unit(CONFIG))
    got = p._fast_sample(raw, 0, raw[0] >> layout.TYPE_SHIFT, len(raw) - 5)  # the fast path, no fallback
    assert got is not None and got == unit
    ref = _run([encode_unit(CONFIG), raw], False, None)
    fast = _run([encode_unit(CONFIG), raw], True, None)
    assert fast == ref and fast[0] == [CONFIG, unit]


def test_the_decoder_table_stays_bounded_when_counts_vary() -> None:
    from arfsec.stream.live import _MAX_DECODERS

    p = LiveParser()
    p.feed(encode_unit(CONFIG))
    for count in range(1, 3 * _MAX_DECODERS):
        units = p.feed(encode_unit(BlendshapeUnit(count, 0, range(count), np.zeros(count, np.float32))))
        assert len(units) == 1 and units[0].count == count
        assert len(p._decoders) <= _MAX_DECODERS


def test_a_unit_shorter_than_its_count_builds_no_decoder() -> None:
    raw = bytearray(encode_unit(BlendshapeUnit(1, 0, range(4), np.zeros(4, np.float32))))
    raw[12] = 0xFF  # count - 1 now 65,283: far more entries than the unit has bytes for
    p = LiveParser()
    p.feed(encode_unit(CONFIG))
    with pytest.raises(ArfError, match="byte offset"):
        p.feed(bytes(raw))
    assert p._decoders == {}


def test_unknown_units_leave_the_decoder_table_alone() -> None:
    from arfsec.stream import UnknownUnit

    p = LiveParser(keep_unknown=True)
    p.feed(encode_unit(CONFIG))
    p.feed(encode_unit(BlendshapeUnit(1, 0, range(3), np.zeros(3, np.float32))))
    table = dict(p._decoders)
    for k in range(200):  # payloads that would read as 200 different (flags, count) heads
        got = p.feed(encode_unit(UnknownUnit(100, -1, k.to_bytes(2, "big") * 8)))
        assert len(got) == 1 and isinstance(got[0], UnknownUnit)
    assert p._decoders == table and len(table) == 1
