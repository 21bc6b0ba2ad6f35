"""Hand-built glTF documents for the cases the real assets do not cover (several weight sets,
primitives, strips, mirrored nodes). Independent of arfsec's writer on purpose."""

from __future__ import annotations

from typing import Any

import numpy as np

from tests.codec.gltf_factory import glb

_TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}
_CT = {np.dtype("<f4"): 5126, np.dtype("<u2"): 5123, np.dtype("<u1"): 5121, np.dtype("<u4"): 5125}


class Doc:
    def __init__(self) -> None:
        self.bin = b""
        self.json: dict[str, Any] = {"asset": {"version": "2.0"}, "accessors": [], "bufferViews": [],
                                     "nodes": [], "meshes": []}

    def acc(self, arr: np.ndarray, *, bounds: bool = False, normalized: bool = False) -> int:
        a = np.ascontiguousarray(arr)
        self.bin += b"\0" * (-len(self.bin) % 4)
        self.json["bufferViews"].append({"buffer": 0, "byteOffset": len(self.bin), "byteLength": a.nbytes})
        self.bin += a.tobytes()
        width = 1 if a.ndim == 1 else int(np.prod(a.shape[1:]))
        entry: dict[str, Any] = {"bufferView": len(self.json["bufferViews"]) - 1, "componentType": _CT[a.dtype],
                                 "count": int(a.shape[0]), "type": _TYPES[width]}
        if normalized:
            entry["normalized"] = True
        if bounds:
            flat = a.reshape(a.shape[0], -1)
            entry["min"] = [float(v) for v in flat.min(0)]
            entry["max"] = [float(v) for v in flat.max(0)]
        self.json["accessors"].append(entry)
        return len(self.json["accessors"]) - 1

    def prim(self, positions: np.ndarray, indices: np.ndarray | None = None, mode: int = 4,
             **attrs: np.ndarray) -> dict[str, Any]:
        p: dict[str, Any] = {"attributes": {"POSITION": self.acc(positions.astype("<f4"), bounds=True)}}
        for name, arr in attrs.items():
            p["attributes"][name] = self.acc(arr)
        if indices is not None:
            p["indices"] = self.acc(indices.astype("<u2"))
        if mode != 4:
            p["mode"] = mode
        return p

    def node(self, **fields: Any) -> int:
        self.json["nodes"].append(fields)
        return len(self.json["nodes"]) - 1

    def mesh(self, *prims: dict[str, Any], **fields: Any) -> int:
        self.json["meshes"].append({"primitives": list(prims), **fields})
        return len(self.json["meshes"]) - 1

    def glb(self, roots: list[int]) -> bytes:
        doc = dict(self.json)
        doc["scene"] = 0
        doc["scenes"] = [{"nodes": roots}]
        doc["buffers"] = [{"byteLength": len(self.bin)}]
        return glb(doc, self.bin)
