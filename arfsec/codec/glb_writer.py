"""GLB writer for the geometry arfsec produces (meshes, blendshape targets, LOD copies).

Deterministic by construction: the same arrays give the same bytes (fixed key order, compact
separators, no timestamps), so a package built twice hashes and signs the same. Each
attribute gets its own tightly packed bufferView, 4-byte aligned, and POSITION accessors carry
the min/max glTF requires. Inputs are checked here so that we never write a GLB our own
reader (or the Khronos validator) would refuse.

Blendshape targets in ARF are full meshes (absolute positions, base topology), so the common
case is a geometry-only GLB::

    glb = write_geometry_glb(positions, triangles, normals=normals)

Skinned meshes and glTF morph targets (displacements) use `MeshData`/`PrimitiveData`
with `write_glb`.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "GENERATOR",
    "ImageData",
    "MeshData",
    "PrimitiveData",
    "write_geometry_glb",
    "write_glb",
]

GENERATOR = "arfsec"
_ARRAY_BUFFER = 34962
_ELEMENT_ARRAY_BUFFER = 34963
_U16_VERTEX_LIMIT = 65536  # indices below 65535, the reserved primitive-restart value


@dataclass(eq=False)
class PrimitiveData:
    """One primitive. Floats of any precision are stored as float32 (glTF has no other).

    `indices` may be flat `[N]` or `[T, 3]`. `targets` are glTF morph targets, i.e.
    *displacements* from the base, keyed `POSITION`/`NORMAL`/`TANGENT`.
    """

    positions: npt.ArrayLike
    indices: npt.ArrayLike | None = None
    normals: npt.ArrayLike | None = None
    uvs: npt.ArrayLike | None = None
    joints: npt.ArrayLike | None = None
    weights: npt.ArrayLike | None = None
    targets: Sequence[Mapping[str, npt.ArrayLike]] = ()
    material: int | None = None
    mode: int = 4


@dataclass(eq=False)
class MeshData:
    """One glTF mesh (one node in the scene). `target_names` go to `extras.targetNames`,
    the de-facto convention every importer reads; `weights` are the default morph weights."""

    primitives: Sequence[PrimitiveData]
    name: str | None = None
    target_names: Sequence[str] | None = None
    weights: Sequence[float] | None = None
    extras: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class ImageData:
    """An image embedded in the BIN chunk; image `i` also gets texture `i` for materials."""

    data: bytes
    mime_type: str
    name: str | None = None


_TARGET_ATTRIBUTES = {"POSITION": 3, "NORMAL": 3, "TANGENT": 3}


class _Builder:
    def __init__(self) -> None:
        self.bin = bytearray()
        self.views: list[dict[str, Any]] = []
        self.accessors: list[dict[str, Any]] = []

    def view(self, data: bytes, target: int | None) -> int:
        self.bin.extend(b"\0" * (-len(self.bin) % 4))
        bv: dict[str, Any] = {"buffer": 0, "byteOffset": len(self.bin), "byteLength": len(data)}
        if target is not None:
            bv["target"] = target
        self.bin.extend(data)
        self.views.append(bv)
        return len(self.views) - 1

    def accessor(self, arr: npt.NDArray[Any], type_: str, component_type: int, *,
                 target: int | None = _ARRAY_BUFFER, bounds: bool = False) -> int:
        acc: dict[str, Any] = {
            "bufferView": self.view(arr.tobytes(), target),
            "componentType": component_type,
            "count": int(arr.shape[0]),
            "type": type_,
        }
        if bounds:
            flat = arr.reshape(arr.shape[0], -1)
            acc["min"] = [float(v) for v in flat.min(axis=0)]
            acc["max"] = [float(v) for v in flat.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def _floats(value: npt.ArrayLike, width: int, n: int | None, what: str) -> npt.NDArray[np.float32]:
    arr = np.asarray(value)
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{what} must be numeric, not {arr.dtype}")
    out = np.ascontiguousarray(arr, dtype="<f4")
    if out.ndim != 2 or out.shape[1] != width or (n is not None and out.shape[0] != n):
        rows = "V" if n is None else str(n)
        raise ValueError(f"{what} must have shape [{rows}, {width}], not {list(out.shape)}")
    if out.shape[0] == 0:
        raise ValueError(f"{what} is empty; glTF accessors hold at least one element")
    if not np.isfinite(out).all():
        raise ValueError(f"{what} holds NaN or infinite values")
    return out


def _integers(value: npt.ArrayLike, what: str) -> npt.NDArray[np.int64]:
    arr = np.asarray(value)
    if arr.size and arr.dtype.kind not in "iu":
        raise ValueError(f"{what} must be integers, not {arr.dtype}")
    return arr.astype(np.int64, copy=False)


def _write_primitive(b: _Builder, prim: PrimitiveData, path: str,
                     n_materials: int) -> dict[str, Any]:
    if not 0 <= prim.mode <= 6:
        raise ValueError(f"{path}.mode {prim.mode} is not 0..6")
    positions = _floats(prim.positions, 3, None, f"{path}.positions")
    n = int(positions.shape[0])
    attrs: dict[str, int] = {"POSITION": b.accessor(positions, "VEC3", 5126, bounds=True)}
    if prim.normals is not None:
        attrs["NORMAL"] = b.accessor(_floats(prim.normals, 3, n, f"{path}.normals"), "VEC3", 5126)
    if prim.uvs is not None:
        attrs["TEXCOORD_0"] = b.accessor(_floats(prim.uvs, 2, n, f"{path}.uvs"), "VEC2", 5126)
    if (prim.joints is None) != (prim.weights is None):
        raise ValueError(f"{path}: joints and weights go together")
    if prim.joints is not None and prim.weights is not None:
        joints = _integers(prim.joints, f"{path}.joints")
        if joints.shape != (n, 4):
            raise ValueError(f"{path}.joints must have shape [{n}, 4], not {list(joints.shape)}")
        if int(joints.min()) < 0 or int(joints.max()) > 0xFFFF:
            raise ValueError(f"{path}.joints must lie in 0..65535")
        attrs["JOINTS_0"] = b.accessor(joints.astype("<u2"), "VEC4", 5123)
        weights = _floats(prim.weights, 4, n, f"{path}.weights")
        if (weights < 0).any():
            raise ValueError(f"{path}.weights must not be negative")
        attrs["WEIGHTS_0"] = b.accessor(weights, "VEC4", 5126)
    out: dict[str, Any] = {"attributes": attrs}
    if prim.indices is not None:
        indices = _integers(prim.indices, f"{path}.indices").reshape(-1)
        if indices.size == 0:
            raise ValueError(f"{path}.indices is empty; pass None for a non-indexed primitive")
        if int(indices.min()) < 0 or int(indices.max()) >= n:
            raise ValueError(f"{path}.indices must lie in 0..{n - 1}")
        if prim.mode == 4 and indices.size % 3:
            raise ValueError(f"{path}.indices: {indices.size} is not a multiple of 3")
        if n < _U16_VERTEX_LIMIT:
            out["indices"] = b.accessor(indices.astype("<u2"), "SCALAR", 5123,
                                        target=_ELEMENT_ARRAY_BUFFER)
        else:
            out["indices"] = b.accessor(indices.astype("<u4"), "SCALAR", 5125,
                                        target=_ELEMENT_ARRAY_BUFFER)
    elif prim.mode == 4 and n % 3:
        raise ValueError(f"{path}: {n} vertices without indices is not a triangle list")
    if prim.mode != 4:
        out["mode"] = prim.mode
    if prim.material is not None:
        if not 0 <= prim.material < n_materials:
            raise ValueError(f"{path}.material {prim.material} but {n_materials} materials")
        out["material"] = prim.material
    targets = []
    for t, target in enumerate(prim.targets):
        entry: dict[str, int] = {}
        for name in sorted(target):
            if name not in _TARGET_ATTRIBUTES:
                raise ValueError(f"{path}.targets[{t}]: {name!r} is not POSITION/NORMAL/TANGENT")
            arr = _floats(target[name], _TARGET_ATTRIBUTES[name], n, f"{path}.targets[{t}].{name}")
            # glTF requires min/max on every POSITION accessor, morph targets included.
            entry[name] = b.accessor(arr, "VEC3", 5126, bounds=name == "POSITION")
        targets.append(entry)
    if targets:
        out["targets"] = targets
    return out


def write_glb(
    meshes: Sequence[MeshData],
    *,
    images: Sequence[ImageData] = (),
    materials: Sequence[Mapping[str, Any]] = (),
    extras: Mapping[str, Any] | None = None,
) -> bytes:
    """Write meshes (each placed on its own root node of scene 0) as a GLB.

    Args:
        materials: raw glTF material objects, written as given; they may reference textures
            by image index.
        extras: JSON-serialisable root `extras` (no NaN).

    Raises:
        ValueError: shapes, index ranges, non-finite values, inconsistent morph targets.
    """
    b = _Builder()
    doc: dict[str, Any] = {"asset": {"version": "2.0", "generator": GENERATOR}}
    mesh_json: list[dict[str, Any]] = []
    for m, mesh in enumerate(meshes):
        if not mesh.primitives:
            raise ValueError(f"meshes[{m}] has no primitives")
        prims = [_write_primitive(b, p, f"meshes[{m}].primitives[{i}]", len(materials))
                 for i, p in enumerate(mesh.primitives)]
        n_targets = {len(p.get("targets", [])) for p in prims}
        if len(n_targets) != 1:
            raise ValueError(f"meshes[{m}]: every primitive needs the same number of targets")
        (count,) = n_targets
        entry: dict[str, Any] = {"primitives": prims}
        if mesh.name is not None:
            entry["name"] = mesh.name
        if mesh.weights is not None:
            if len(mesh.weights) != count:
                raise ValueError(f"meshes[{m}].weights needs {count} values")
            entry["weights"] = [float(w) for w in mesh.weights]
        mesh_extras = dict(mesh.extras)
        if mesh.target_names is not None:
            if len(mesh.target_names) != count:
                raise ValueError(f"meshes[{m}].target_names needs {count} names")
            mesh_extras["targetNames"] = [str(s) for s in mesh.target_names]
        if mesh_extras:
            entry["extras"] = mesh_extras
        mesh_json.append(entry)
    if mesh_json:
        nodes: list[dict[str, Any]] = []
        for m, mesh in enumerate(meshes):
            node: dict[str, Any] = {"mesh": m}
            if mesh.name is not None:
                node["name"] = mesh.name
            nodes.append(node)
        doc["scene"] = 0
        doc["scenes"] = [{"nodes": list(range(len(nodes)))}]
        doc["nodes"] = nodes
        doc["meshes"] = mesh_json
    if materials:
        doc["materials"] = [dict(mat) for mat in materials]
    if images:
        image_json: list[dict[str, Any]] = []
        for image in images:
            img: dict[str, Any] = {"bufferView": b.view(bytes(image.data), None),
                                   "mimeType": image.mime_type}
            if image.name is not None:
                img["name"] = image.name
            image_json.append(img)
        doc["textures"] = [{"source": i} for i in range(len(images))]
        doc["images"] = image_json
    if b.accessors:
        doc["accessors"] = b.accessors
    if b.views:
        doc["bufferViews"] = b.views
        doc["buffers"] = [{"byteLength": len(b.bin)}]
    if extras:
        doc["extras"] = dict(extras)
    return _assemble(doc, bytes(b.bin) if b.views else None)


def _assemble(doc: dict[str, Any], bin_data: bytes | None) -> bytes:
    text = json.dumps(doc, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    json_bytes = text.encode("utf-8")
    json_bytes += b" " * (-len(json_bytes) % 4)
    parts = [struct.pack("<II", len(json_bytes), 0x4E4F534A), json_bytes]
    if bin_data is not None:
        padded = bin_data + b"\0" * (-len(bin_data) % 4)
        parts += [struct.pack("<II", len(padded), 0x004E4942), padded]
    body = b"".join(parts)
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def write_geometry_glb(
    positions: npt.ArrayLike,
    indices: npt.ArrayLike | None,
    *,
    normals: npt.ArrayLike | None = None,
    uvs: npt.ArrayLike | None = None,
    name: str | None = None,
) -> bytes:
    """One mesh, one primitive, no materials: the shape of an ARF blendshape target."""
    prim = PrimitiveData(positions=positions, indices=indices, normals=normals, uvs=uvs)
    return write_glb([MeshData(primitives=[prim], name=name)])
