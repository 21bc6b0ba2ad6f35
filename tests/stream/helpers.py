"""Builders and decoder drivers shared by the stream tests (no ../shared needed)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from arfsec.errors import ArfError
from arfsec.stream import (
    BlendshapeUnit,
    ConfigUnit,
    JointUnit,
    LandmarkUnit,
    LiveParser,
    StreamConstraints,
    TextureUnit,
    Unit,
    decode_stream,
    decode_track,
)

PROFILE = "urn:mpeg:avatar:animation:body:2024"
CONFIG = ConfigUnit(0, PROFILE, 30.0)


def f32(*values: float) -> np.ndarray:
    return np.array(values, dtype=np.float32)


def eye(n: int = 1) -> np.ndarray:
    return np.tile(np.eye(4, dtype=np.float32).reshape(16), (n, 1))


def blend(ts: int, set_id: int = 0, n: int = 3, conf: bool = False, seed: int = 0) -> BlendshapeUnit:
    rng = np.random.default_rng(seed)
    w = rng.random(n, dtype=np.float32)
    return BlendshapeUnit(ts, set_id, np.arange(n), w, rng.random(n, dtype=np.float32) if conf else None)


def texture(ts: int, set_id: int = 0, n: int = 2, conf: bool = False) -> TextureUnit:
    w = np.linspace(0, 1, n, dtype=np.float32)
    return TextureUnit(ts, set_id, np.arange(n), w, w[::-1].copy() if conf else None)


def joint(ts: int, set_id: int = 0, n: int = 2, vel: bool = False) -> JointUnit:
    m = eye(n)
    m[:, 3] = np.arange(n, dtype=np.float32) * 0.5
    return JointUnit(ts, set_id, np.arange(n) + 1, m, m * 2 if vel else None)


def landmark(
    ts: int, set_id: int = 0, n: int = 2, is_3d: bool = True, vel: bool = False, conf: bool = False
) -> LandmarkUnit:
    dims = 3 if is_3d else 2
    coords = np.arange(n * dims, dtype=np.float32).reshape(n, dims) / 4
    return LandmarkUnit(
        ts,
        set_id,
        is_3d,
        np.arange(n) * 2,
        coords,
        np.full(n, 0.125, np.float32) if vel else None,
        np.full(n, 0.75, np.float32) if conf else None,
    )


def every_shape(ts: int = 1) -> list[Unit]:
    """One unit of every type with every flag combination."""
    units: list[Unit] = []
    for c in (False, True):
        units += [blend(ts, conf=c), texture(ts, conf=c), joint(ts, vel=c)]
    for is_3d in (False, True):
        for v in (False, True):
            for c in (False, True):
                units.append(landmark(ts, is_3d=is_3d, vel=v, conf=c))
    return units


def outcome(fn: Callable[[], Any]) -> tuple[str, Any, str] | Any:
    """The value, or the error as (class, offset, message) so decoders can be compared."""
    try:
        return fn()
    except ArfError as e:
        return (type(e).__name__, getattr(e, "offset", None), str(e))


def live_units(
    data: bytes, sizes: Sequence[int] | None = None, constraints: StreamConstraints | None = None
) -> list[Unit]:
    """Feed `data` in chunks of the given sizes (cycled; default one byte), then close."""
    p = LiveParser(constraints)
    out: list[Unit] = []
    sizes = list(sizes or [1])
    i = k = 0
    while i < len(data):
        step = max(1, sizes[k % len(sizes)])
        out += p.feed(data[i : i + step])
        i += step
        k += 1
    p.close()
    return out


def all_decoders(
    data: bytes, constraints: StreamConstraints | None = None
) -> dict[str, tuple[str, Any, str] | list[Unit]]:
    """What every decoder makes of `data`: unit lists on success, error triples on failure."""
    return {
        "stream": outcome(lambda: decode_stream(data, constraints=constraints).units),
        "track": outcome(lambda: decode_track(data, constraints=constraints).to_units()),
        "live_whole": outcome(lambda: live_units(data, [len(data) or 1], constraints)),
        "live_bytes": outcome(lambda: live_units(data, [1], constraints)),
        "live_mixed": outcome(lambda: live_units(data, [3, 17, 1, 64], constraints)),
    }


def assert_agree(data: bytes, constraints: StreamConstraints | None = None) -> Any:
    """All decoders give the same units, or the same error at the same offset; return it."""
    results = all_decoders(data, constraints)
    first = results["stream"]
    for name, r in results.items():
        assert r == first, f"{name} disagrees with decode_stream: {r!r} != {first!r}"
    return first
