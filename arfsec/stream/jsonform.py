"""AAU units to and from JSON, in the shape of the `decoded` values of `vectors.json`.

The JSON form exists for inspection (`arf stream dump`), fixtures and hand-written test streams;
the layout it mirrors is ARF.md section 7. Floats are the exact float32 values widened to Python
floats (0.9 reads back as 0.8999999761581421), so JSON -> units -> bytes is lossless and a dump
of a stream re-encodes to the same bytes.

```
CONFIG     {"type", "timestamp", "profile", "timescale"}
BLENDSHAPE {"type", "timestamp", "set", "entries": [{"index", "weight", "confidence"?}]}
TEXTURE    as BLENDSHAPE
JOINT      {"type", "timestamp", "set", "entries": [{"index", "matrix": [16], "velocity"?: [16]}]}
LANDMARK   {"type", "timestamp", "set", "is3d",
            "entries": [{"index", "coord": [2|3], "velocity"?: float, "confidence"?: float}]}
UNKNOWN    {"type", "code", "length", "offset", "payload": hex}   (vectors.json shows code, length)
```
Optional keys are all present or all absent within one unit, since one flag bit covers the unit.
Malformed JSON input raises `ValueError` naming the JSON path.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from arfsec.stream import layout
from arfsec.stream.units import (
    BlendshapeUnit,
    ConfigUnit,
    JointUnit,
    LandmarkUnit,
    TextureUnit,
    Unit,
    UnknownUnit,
)

__all__ = ["unit_from_json", "unit_to_json", "units_from_json", "units_to_json"]


# --- units -> JSON ----------------------------------------------------------------------------
def units_to_json(units: Iterable[Unit]) -> list[dict[str, Any]]:
    return [unit_to_json(u) for u in units]


def unit_to_json(unit: Unit) -> dict[str, Any]:
    if isinstance(unit, ConfigUnit):
        return {
            "type": "CONFIG",
            "timestamp": unit.timestamp,
            "profile": unit.profile,
            "timescale": unit.timescale,
        }
    if isinstance(unit, UnknownUnit):
        return {
            "type": "UNKNOWN",
            "code": unit.type_code,
            "length": unit.length,
            "offset": unit.offset,
            "payload": unit.payload.hex(),
        }
    head: dict[str, Any] = {
        "type": layout.TYPE_NAMES[unit.type_code],
        "timestamp": unit.timestamp,
        "set": unit.set_id,
    }
    idx = unit.indices.tolist()
    columns: list[tuple[str, list[Any]]] = []
    if isinstance(unit, BlendshapeUnit | TextureUnit):
        columns.append(("weight", unit.weights.tolist()))
        if unit.confidences is not None:
            columns.append(("confidence", unit.confidences.tolist()))
    elif isinstance(unit, JointUnit):
        columns.append(("matrix", unit.matrices.tolist()))
        if unit.velocities is not None:
            columns.append(("velocity", unit.velocities.tolist()))
    else:
        head["is3d"] = unit.is_3d
        columns.append(("coord", unit.coords.tolist()))
        if unit.velocities is not None:
            columns.append(("velocity", unit.velocities.tolist()))
        if unit.confidences is not None:
            columns.append(("confidence", unit.confidences.tolist()))
    head["entries"] = [
        {"index": i, **{name: col[k] for name, col in columns}} for k, i in enumerate(idx)
    ]
    return head


# --- JSON -> units ----------------------------------------------------------------------------
def units_from_json(items: Sequence[Any]) -> list[Unit]:
    if not isinstance(items, list | tuple):
        raise ValueError("$: expected a list of units")
    return [unit_from_json(item, f"$[{k}]") for k, item in enumerate(items)]


def unit_from_json(obj: Any, path: str = "$") -> Unit:
    """One unit from its JSON form; `ValueError` names the offending JSON path."""
    if not isinstance(obj, dict):
        raise ValueError(f"{path}: expected an object")
    kind = obj.get("type")
    try:
        if kind == "CONFIG":
            _keys(obj, path, {"type", "timestamp", "profile", "timescale"})
            profile = obj["profile"]
            if not isinstance(profile, str):
                raise ValueError(f"{path}.profile: expected a string")
            return ConfigUnit(
                _uint(obj, "timestamp", path),
                profile,
                _number(obj["timescale"], f"{path}.timescale"),
            )
        if kind == "UNKNOWN":
            return _unknown(obj, path)
        if kind in ("BLENDSHAPE", "TEXTURE"):
            return _weighted(obj, path, BlendshapeUnit if kind == "BLENDSHAPE" else TextureUnit)
        if kind == "JOINT":
            return _joint(obj, path)
        if kind == "LANDMARK":
            return _landmark(obj, path)
    except KeyError as e:
        raise ValueError(f"{path}: missing key {e.args[0]!r}") from None
    except (TypeError, ValueError) as e:
        if str(e).startswith(path):
            raise
        raise ValueError(f"{path}: {e}") from None
    raise ValueError(f"{path}.type: unknown unit type {kind!r}")


def _keys(obj: dict[str, Any], path: str, allowed: set[str]) -> None:
    extra = set(obj) - allowed
    if extra:
        raise ValueError(f"{path}: unexpected keys {sorted(extra)}")


def _uint(obj: dict[str, Any], key: str, path: str) -> int:
    v = obj[key]
    if isinstance(v, bool) or not isinstance(v, int):
        raise ValueError(f"{path}.{key}: expected an integer")
    return v


def _number(v: Any, path: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ValueError(f"{path}: expected a number")
    f = float(v)
    if not math.isfinite(f):
        raise ValueError(f"{path}: expected a finite number")
    return f


def _numbers(v: Any, n: int, path: str) -> list[float]:
    if not isinstance(v, list) or len(v) != n:
        raise ValueError(f"{path}: expected a list of {n} numbers")
    return [_number(x, f"{path}[{k}]") for k, x in enumerate(v)]


def _entries(
    obj: dict[str, Any], path: str, optional: tuple[str, ...]
) -> tuple[list[dict[str, Any]], dict[str, bool]]:
    entries = obj["entries"]
    if not isinstance(entries, list) or not entries:
        raise ValueError(f"{path}.entries: expected a non-empty list")
    present: dict[str, bool] = {}
    for k, e in enumerate(entries):
        if not isinstance(e, dict):
            raise ValueError(f"{path}.entries[{k}]: expected an object")
        for name in optional:
            has = name in e
            if present.setdefault(name, has) != has:
                raise ValueError(
                    f"{path}.entries[{k}].{name}: present in some entries only "
                    "(one flag bit covers the whole unit)"
                )
    return entries, present


def _indices(entries: list[dict[str, Any]], path: str) -> np.ndarray[Any, Any]:
    out = []
    for k, e in enumerate(entries):
        v = e.get("index")
        if isinstance(v, bool) or not isinstance(v, int):
            raise ValueError(f"{path}.entries[{k}].index: expected an integer")
        out.append(v)
    return np.asarray(out)


def _column(entries: list[dict[str, Any]], name: str, path: str) -> np.ndarray[Any, Any]:
    return np.array(
        [_number(e[name], f"{path}.entries[{k}].{name}") for k, e in enumerate(entries)],
        dtype=np.float64,
    )


def _matrix_column(
    entries: list[dict[str, Any]], name: str, n: int, path: str
) -> np.ndarray[Any, Any]:
    return np.array(
        [_numbers(e[name], n, f"{path}.entries[{k}].{name}") for k, e in enumerate(entries)],
        dtype=np.float64,
    ).reshape(len(entries), n)


def _weighted(obj: dict[str, Any], path: str, cls: type[BlendshapeUnit | TextureUnit]) -> Unit:
    _keys(obj, path, {"type", "timestamp", "set", "entries"})
    entries, present = _entries(obj, path, ("confidence",))
    _entry_keys(entries, path, {"index", "weight", "confidence"})
    conf = _column(entries, "confidence", path) if present["confidence"] else None
    return cls(
        _uint(obj, "timestamp", path),
        _uint(obj, "set", path),
        _indices(entries, path),
        _column(entries, "weight", path),
        conf,
    )


def _joint(obj: dict[str, Any], path: str) -> Unit:
    _keys(obj, path, {"type", "timestamp", "set", "entries"})
    entries, present = _entries(obj, path, ("velocity",))
    _entry_keys(entries, path, {"index", "matrix", "velocity"})
    vel = (
        _matrix_column(entries, "velocity", layout.JOINT_VELOCITY_FLOATS, path)
        if present["velocity"]
        else None
    )
    return JointUnit(
        _uint(obj, "timestamp", path),
        _uint(obj, "set", path),
        _indices(entries, path),
        _matrix_column(entries, "matrix", layout.MATRIX_FLOATS, path),
        vel,
    )


def _landmark(obj: dict[str, Any], path: str) -> Unit:
    _keys(obj, path, {"type", "timestamp", "set", "is3d", "entries"})
    is_3d = obj["is3d"]
    if not isinstance(is_3d, bool):
        raise ValueError(f"{path}.is3d: expected a boolean")
    entries, present = _entries(obj, path, ("velocity", "confidence"))
    _entry_keys(entries, path, {"index", "coord", "velocity", "confidence"})
    dims = layout.LANDMARK_3D_FLOATS if is_3d else layout.LANDMARK_2D_FLOATS
    return LandmarkUnit(
        _uint(obj, "timestamp", path),
        _uint(obj, "set", path),
        is_3d,
        _indices(entries, path),
        _matrix_column(entries, "coord", dims, path),
        _column(entries, "velocity", path) if present["velocity"] else None,
        _column(entries, "confidence", path) if present["confidence"] else None,
    )


def _entry_keys(entries: list[dict[str, Any]], path: str, allowed: set[str]) -> None:
    for k, e in enumerate(entries):
        _keys(e, f"{path}.entries[{k}]", allowed)


def _unknown(obj: dict[str, Any], path: str) -> Unit:
    _keys(obj, path, {"type", "code", "length", "offset", "payload", "note"})
    payload_hex = obj.get("payload")
    if not isinstance(payload_hex, str):
        raise ValueError(f"{path}.payload: an UNKNOWN unit needs its payload as hex to be encoded")
    try:
        payload = bytes.fromhex(payload_hex)
    except ValueError:
        raise ValueError(f"{path}.payload: not a hex string") from None
    if "length" in obj and _uint(obj, "length", path) != len(payload):
        raise ValueError(f"{path}.length: {obj['length']} but the payload has {len(payload)} bytes")
    offset = _uint(obj, "offset", path) if "offset" in obj else -1
    return UnknownUnit(_uint(obj, "code", path), offset, payload)
