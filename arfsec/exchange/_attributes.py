"""Vertex attributes beyond position, normal and the first UV set, carried through exchange.

A glTF primitive may hold further UV sets (`TEXCOORD_1`, ...: a material's `texCoord` names
them, e.g. a lightmap or a detail texture), vertex colours (`COLOR_n`) and tangents
(`TANGENT`, for normal maps). ARF meshes are GLBs, so they keep all of them; the importer and
the exporter both read them here. Anything else (`_CUSTOM` application attributes, a set
number past 999) is dropped and named in a warning, never lost silently.

Unit vectors are checked: NORMAL and the xyz of TANGENT must have length 1 (the Khronos
validator refuses anything else); vectors that are not are normalised and reported.
"""

from __future__ import annotations

import re
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from arfsec.codec.gltf import GltfAsset, Primitive

__all__ = ["CARRIED", "extra_attributes", "unit_vectors"]

F32 = npt.NDArray[np.float32]
Warn = Callable[[str], None]

#: Attribute names the exchange carries besides POSITION, NORMAL, TEXCOORD_0 and skin sets.
CARRIED = re.compile(r"^(TEXCOORD_[1-9][0-9]{0,2}|COLOR_(0|[1-9][0-9]{0,2})|TANGENT)$")
_HANDLED = re.compile(r"^(POSITION|NORMAL|TEXCOORD_0|JOINTS_\d+|WEIGHTS_\d+)$")
_TYPES = {"TEXCOORD": ("VEC2",), "COLOR": ("VEC3", "VEC4"), "TANGENT": ("VEC4",)}
#: Largest |length - 1| accepted as unit: float32 rounding of a normalised vector, with room.
UNIT_TOLERANCE = 1e-4


def extra_attributes(asset: GltfAsset, prim: Primitive, where: str, warn: Warn) -> dict[str, F32]:
    """TEXCOORD_n (n >= 1), COLOR_n and TANGENT of a primitive as float32 arrays, by name.

    Attributes of another kind, or of a type glTF does not allow for their name, are dropped
    with a warning naming them.
    """
    out: dict[str, F32] = {}
    for name, acc in sorted(prim.attributes.items()):
        if _HANDLED.match(name):
            continue
        if not CARRIED.match(name):
            warn(f"{where}.attributes.{name}: not a glTF attribute arfsec carries (TEXCOORD_n, COLOR_n, "
                 "TANGENT); dropped")
            continue
        info = asset.accessor_info(acc)
        allowed = _TYPES[name.split("_")[0]]
        if info.type not in allowed:
            warn(f"{where}.attributes.{name} is {info.type}, glTF allows {' or '.join(allowed)}; dropped")
            continue
        values = np.ascontiguousarray(asset.accessor(acc), dtype=np.float32)
        if not np.isfinite(values).all():
            warn(f"{where}.attributes.{name} holds NaN or infinite values; dropped")
            continue
        out[name] = values
    return out


def unit_vectors(v: npt.NDArray[np.floating], what: str, warn: Warn) -> F32:
    """`v` [N, 3] with every non-zero row scaled to length 1; reported when the source's rows
    were not unit length (zero rows cannot be fixed and are reported as such)."""
    v64 = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v64, axis=1)
    zero = n < 1e-12
    off = np.abs(n - 1.0) > UNIT_TOLERANCE
    if off.any():
        bad = int(np.count_nonzero(off & ~zero))
        if bad:
            warn(f"{what}: {bad} of {len(v64)} vectors are not unit length (up to "
                 f"{float(np.max(np.abs(n[~zero] - 1.0))):.3g} off); normalised")
        if zero.any():
            warn(f"{what}: {int(np.count_nonzero(zero))} vectors have length 0 and cannot be normalised")
    out = v64 / np.where(zero, 1.0, n)[:, None]
    return out.astype(np.float32)
