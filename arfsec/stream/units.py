"""Typed AAU units, and the plain-parameter description of an avatar a stream is checked against.

One dataclass per unit type of ARF.md section 7 (byte layout in `arfsec.stream.layout`). Entry
data are numpy arrays in native byte order (indices `uint16`, values `float32`) so that the
animation layer can use them without a copy. A constructed unit is validated on creation, so any
unit that exists can be encoded: the encoder never writes what the decoder would refuse.

```python
>>> import numpy as np
>>> u = BlendshapeUnit(timestamp=3, set_id=0, indices=[9, 10], weights=[0.5, 0.25])
>>> u.count, u.flags
(2, 0)

```
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

from arfsec.stream import layout

__all__ = [
    "BlendshapeUnit",
    "ConfigUnit",
    "JointUnit",
    "LandmarkUnit",
    "SampleUnit",
    "StreamConstraints",
    "StreamWarning",
    "TextureUnit",
    "Unit",
    "UnknownUnit",
]

F32 = np.dtype(np.float32)
U16 = np.dtype(np.uint16)
F32Array: TypeAlias = NDArray[np.float32]
U16Array: TypeAlias = NDArray[np.uint16]


# --- validation helpers (only for units built by callers; decoders bypass them) --------------
def _int(name: str, value: object, maximum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise TypeError(f"{name} must be an int, not {type(value).__name__}")
    v = int(value)
    if not 0 <= v <= maximum:
        raise ValueError(f"{name} {v} is outside 0..{maximum}")
    return v


def _indices(value: Any) -> U16Array:
    arr = np.asarray(value)
    if arr.dtype != U16:
        if arr.size and arr.dtype.kind not in "iu":
            raise TypeError(f"indices must be integers, not {arr.dtype}")
        if arr.size and (arr.min() < 0 or arr.max() > layout.MAX_SET_ID):
            raise ValueError("indices must fit in uint16")
        arr = arr.astype(U16)
    if arr.ndim != 1 or not 1 <= arr.shape[0] <= layout.MAX_COUNT:
        raise ValueError(f"indices must be 1-D with 1..{layout.MAX_COUNT} entries, got {arr.shape}")
    return arr


def _floats(name: str, value: Any, shape: tuple[int, ...]) -> F32Array:
    # Widening first keeps out-of-range doubles visible as inf instead of a silent cast warning.
    if _is_f32(value):
        arr = value
    else:
        with np.errstate(over="ignore", invalid="ignore"):
            arr = np.asarray(value, dtype=np.float64).astype(F32)
    assert isinstance(arr, np.ndarray)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite float32 values (NaN/Inf cannot be encoded)")
    return arr


def _set(obj: object, **values: Any) -> None:
    for k, v in values.items():
        object.__setattr__(obj, k, v)


def _is_f32(value: object) -> bool:
    return isinstance(value, np.ndarray) and value.dtype == F32


def _same(a: object, b: object) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and np.array_equal(a, b)
        )
    return a == b


class _UnitEq:
    """Value equality over fields; arrays compare by dtype, shape and content."""

    __slots__ = ()

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(
            _same(getattr(self, f.name), getattr(other, f.name))
            for f in dataclasses.fields(self)  # type: ignore[arg-type]
        )

    __hash__ = None  # type: ignore[assignment]

    @classmethod
    def _trusted(cls, **values: Any) -> Any:
        """Build without validation: for decoders that have already checked every field."""
        obj = object.__new__(cls)
        for k, v in values.items():
            object.__setattr__(obj, k, v)
        return obj


# --- units ------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False, slots=True)
class ConfigUnit(_UnitEq):
    """Stream configuration; must precede every sample (ARF.md section 7)."""

    type_code: ClassVar[int] = layout.CONFIG
    kind: ClassVar[str] = "config"

    timestamp: int
    #: The animation framework URN arfsec writes, or a producer's own string (libarf's
    #: `arf-body-v1`).
    profile: str
    #: Ticks per second; the float32 value as read, widened to a Python float.
    timescale: float

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "timestamp", _int("timestamp", self.timestamp, layout.MAX_TIMESTAMP)
        )
        if not isinstance(self.profile, str):
            raise TypeError("profile must be a str")
        if len(self.profile.encode("utf-8")) > layout.MAX_PROFILE_BYTES:
            raise ValueError(f"profile is longer than {layout.MAX_PROFILE_BYTES} UTF-8 bytes")
        ts = float(np.float32(self.timescale))
        if not (np.isfinite(ts) and ts > 0):
            raise ValueError(f"timescale must be finite and > 0 as float32, got {self.timescale}")
        object.__setattr__(self, "timescale", ts)


@dataclass(frozen=True, eq=False, slots=True, init=False)
class _WeightedUnit(_UnitEq):
    """Weights for entries of one set: the shared shape of BLENDSHAPE and TEXTURE samples."""

    _confidence_flag: ClassVar[int] = 0

    timestamp: int
    set_id: int
    indices: U16Array
    weights: F32Array
    confidences: F32Array | None = None

    def __init__(
        self,
        timestamp: int,
        set_id: int,
        indices: ArrayLike,
        weights: ArrayLike,
        confidences: ArrayLike | None = None,
    ) -> None:
        _set(self, timestamp=timestamp, set_id=set_id, indices=indices, weights=weights)
        _set(self, confidences=confidences)
        _check_weighted(self)

    @property
    def count(self) -> int:
        return int(self.indices.shape[0])

    @property
    def flags(self) -> int:
        return self._confidence_flag if self.confidences is not None else 0


@dataclass(frozen=True, eq=False, slots=True, init=False)
class BlendshapeUnit(_WeightedUnit):
    """Facial animation sample: weights for shapes of one BlendshapeSet."""

    type_code: ClassVar[int] = layout.BLENDSHAPE
    kind: ClassVar[str] = "blendshape"
    _confidence_flag: ClassVar[int] = layout.BLENDSHAPE_CONFIDENCE


@dataclass(frozen=True, eq=False, slots=True, init=False)
class TextureUnit(_WeightedUnit):
    """Texture animation sample: weights for the targets of one TextureSet (mirrors blendshape)."""

    type_code: ClassVar[int] = layout.TEXTURE
    kind: ClassVar[str] = "texture"
    _confidence_flag: ClassVar[int] = layout.TEXTURE_CONFIDENCE


def _check_weighted(u: _WeightedUnit) -> None:
    object.__setattr__(u, "timestamp", _int("timestamp", u.timestamp, layout.MAX_TIMESTAMP))
    object.__setattr__(u, "set_id", _int("set_id", u.set_id, layout.MAX_SET_ID))
    idx = _indices(u.indices)
    n = idx.shape[0]
    object.__setattr__(u, "indices", idx)
    object.__setattr__(u, "weights", _floats("weights", u.weights, (n,)))
    if u.confidences is not None:
        object.__setattr__(u, "confidences", _floats("confidences", u.confidences, (n,)))


@dataclass(frozen=True, eq=False, slots=True, init=False)
class JointUnit(_UnitEq):
    """Body sample: local transforms replacing the listed joints' poses (ARF.md section 8)."""

    type_code: ClassVar[int] = layout.JOINT
    kind: ClassVar[str] = "joint"

    timestamp: int
    set_id: int
    indices: U16Array
    #: [n, 16] row-major 4x4 (translation at 3, 7, 11).
    matrices: F32Array
    #: [n, 16]; semantics are a GAP in the public material, carried through unchanged.
    velocities: F32Array | None = None

    def __init__(
        self,
        timestamp: int,
        set_id: int,
        indices: ArrayLike,
        matrices: ArrayLike,
        velocities: ArrayLike | None = None,
    ) -> None:
        _set(self, timestamp=timestamp, set_id=set_id, indices=indices, matrices=matrices)
        _set(self, velocities=velocities)
        object.__setattr__(
            self, "timestamp", _int("timestamp", self.timestamp, layout.MAX_TIMESTAMP)
        )
        object.__setattr__(self, "set_id", _int("set_id", self.set_id, layout.MAX_SET_ID))
        idx = _indices(self.indices)
        shape = (idx.shape[0], layout.MATRIX_FLOATS)
        object.__setattr__(self, "indices", idx)
        object.__setattr__(self, "matrices", _floats("matrices", self.matrices, shape))
        if self.velocities is not None:
            vshape = (idx.shape[0], layout.JOINT_VELOCITY_FLOATS)
            object.__setattr__(self, "velocities", _floats("velocities", self.velocities, vshape))

    @property
    def count(self) -> int:
        return int(self.indices.shape[0])

    @property
    def flags(self) -> int:
        return layout.JOINT_VELOCITY if self.velocities is not None else 0


@dataclass(frozen=True, eq=False, slots=True, init=False)
class LandmarkUnit(_UnitEq):
    """Landmark sample: 2-D or 3-D points of one landmark set."""

    type_code: ClassVar[int] = layout.LANDMARK
    kind: ClassVar[str] = "landmark"

    timestamp: int
    set_id: int
    is_3d: bool
    indices: U16Array
    #: [n, 3] when `is_3d`, else [n, 2].
    coords: F32Array
    #: [n]: the layout carries one float per landmark (a GAP: it may become a vector).
    velocities: F32Array | None = None
    confidences: F32Array | None = None

    def __init__(
        self,
        timestamp: int,
        set_id: int,
        is_3d: bool,
        indices: ArrayLike,
        coords: ArrayLike,
        velocities: ArrayLike | None = None,
        confidences: ArrayLike | None = None,
    ) -> None:
        _set(self, timestamp=timestamp, set_id=set_id, is_3d=is_3d, indices=indices)
        _set(self, coords=coords, velocities=velocities, confidences=confidences)
        object.__setattr__(
            self, "timestamp", _int("timestamp", self.timestamp, layout.MAX_TIMESTAMP)
        )
        object.__setattr__(self, "set_id", _int("set_id", self.set_id, layout.MAX_SET_ID))
        if not isinstance(self.is_3d, bool | np.bool_):
            raise TypeError("is_3d must be a bool")
        object.__setattr__(self, "is_3d", bool(self.is_3d))
        idx = _indices(self.indices)
        n = idx.shape[0]
        dims = layout.LANDMARK_3D_FLOATS if self.is_3d else layout.LANDMARK_2D_FLOATS
        object.__setattr__(self, "indices", idx)
        object.__setattr__(self, "coords", _floats("coords", self.coords, (n, dims)))
        if self.velocities is not None:
            object.__setattr__(self, "velocities", _floats("velocities", self.velocities, (n,)))
        if self.confidences is not None:
            conf = _floats("confidences", self.confidences, (n,))
            object.__setattr__(self, "confidences", conf)

    @property
    def count(self) -> int:
        return int(self.indices.shape[0])

    @property
    def flags(self) -> int:
        return (
            (layout.LANDMARK_VELOCITY if self.velocities is not None else 0)
            | (layout.LANDMARK_CONFIDENCE if self.confidences is not None else 0)
            | (layout.LANDMARK_3D if self.is_3d else 0)
        )


@dataclass(frozen=True, eq=False, slots=True)
class UnknownUnit(_UnitEq):
    """A unit of a type arfsec does not know, kept by its length so a stream can be re-encoded."""

    kind: ClassVar[str] = "unknown"

    type_code: int
    #: Byte offset of the unit's header in the stream it came from (-1 when built by a caller).
    offset: int
    payload: bytes = field(default=b"")

    def __post_init__(self) -> None:
        code = _int("type_code", self.type_code, layout.MAX_TYPE_CODE)
        if code in layout.TYPE_NAMES:
            raise ValueError(f"type {code} is a known type ({layout.TYPE_NAMES[code]})")
        if isinstance(self.offset, bool) or not isinstance(self.offset, int) or self.offset < -1:
            raise ValueError("offset must be an int >= -1")
        object.__setattr__(self, "payload", bytes(self.payload))

    @property
    def length(self) -> int:
        return len(self.payload)


SampleUnit: TypeAlias = BlendshapeUnit | JointUnit | LandmarkUnit | TextureUnit
Unit: TypeAlias = ConfigUnit | BlendshapeUnit | JointUnit | LandmarkUnit | TextureUnit | UnknownUnit


# --- avatar description and findings -----------------------------------------------------------
@dataclass(frozen=True, slots=True)
class StreamConstraints:
    """What an avatar offers, as plain numbers, so `stream` need not import `model`.

    `sets` maps `(kind, set_id)` to the number of entries in that set (joints of the Skeleton,
    shapes of the BlendshapeSet, ...); kinds are "blendshape", "joint", "landmark", "texture".
    A unit naming a set absent from `sets`, or an index >= the count, is an error when `strict`,
    else a warning (ARF.md section 9: libarf drops such indices; we refuse or report them).

    ```python
    >>> StreamConstraints({("blendshape", 0): 52, ("joint", 0): 65}).count("joint", 0)
    65

    ```
    """

    sets: Mapping[tuple[str, int], int]
    strict: bool = True
    _by_code: dict[tuple[int, int], int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        by_code: dict[tuple[int, int], int] = {}
        for key, count in self.sets.items():
            if not (isinstance(key, tuple) and len(key) == 2 and key[0] in layout.KIND_CODES):
                raise ValueError(
                    f"constraint key {key!r} must be (kind, set_id), kind in {layout.KINDS}"
                )
            sid = _int("set_id", key[1], layout.MAX_SET_ID)
            by_code[(layout.KIND_CODES[key[0]], sid)] = _int("entry count", count, layout.MAX_COUNT)
        object.__setattr__(self, "sets", dict(self.sets))
        object.__setattr__(self, "_by_code", by_code)

    def count(self, kind: str, set_id: int) -> int | None:
        """Entries in the set, or None when the avatar has no such set."""
        return self._by_code.get((layout.KIND_CODES[kind], set_id))

    def count_for_code(self, type_code: int, set_id: int) -> int | None:
        return self._by_code.get((type_code, set_id))


@dataclass(frozen=True, slots=True)
class StreamWarning:
    """A deviation the reader accepted; located like an error so a user can find it."""

    offset: int
    unit: int
    message: str
    #: What kind of deviation: "reserved_header" and "later_config" are the ones a strict
    #: validation of a stored stream refuses (docs/format-decisions.md, I1); "stream" otherwise.
    code: str = "stream"

    def __str__(self) -> str:
        return f"{self.message} at byte offset {self.offset} (unit {self.unit})"
