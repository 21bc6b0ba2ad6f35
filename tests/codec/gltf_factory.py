"""Build small glTF documents by hand so a test can corrupt exactly one field.

`triangle()` returns a valid document and its binary buffer; tests edit the dict and pack it
with `glb()` or `embedded()`.
"""

from __future__ import annotations

import base64
import copy
import json
import struct
from typing import Any

import numpy as np

POSITIONS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype="<f4")
INDICES = np.array([0, 1, 2], dtype="<u2")


def triangle() -> tuple[dict[str, Any], bytes]:
    """One triangle: positions at 0 (36 bytes), indices at 36 (6 bytes, padded to 8)."""
    bin_data = POSITIONS.tobytes() + INDICES.tobytes() + b"\0\0"
    doc: dict[str, Any] = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
             "min": [0, 0, 0], "max": [1, 1, 0]},
            {"bufferView": 1, "componentType": 5123, "count": 3, "type": "SCALAR"},
        ],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 36, "target": 34962},
            {"buffer": 0, "byteOffset": 36, "byteLength": 6, "target": 34963},
        ],
        "buffers": [{"byteLength": len(bin_data)}],
    }
    return doc, bin_data


def glb(doc: dict[str, Any], bin_data: bytes | None = None, *, raw_json: bytes | None = None,
        version: int = 2, magic: bytes = b"glTF") -> bytes:
    """Pack a GLB with correct padding and lengths (unless the test overrides them)."""
    js = raw_json if raw_json is not None else json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js
    if bin_data is not None:
        padded = bin_data + b"\0" * (-len(bin_data) % 4)
        body += struct.pack("<II", len(padded), 0x004E4942) + padded
    return struct.pack("<4sII", magic, version, 12 + len(body)) + body


def embedded(doc: dict[str, Any], bin_data: bytes) -> bytes:
    """The same document as .gltf text with buffer 0 as a base64 data: URI."""
    doc = copy.deepcopy(doc)
    doc["buffers"][0]["uri"] = ("data:application/octet-stream;base64,"
                                + base64.b64encode(bin_data).decode())
    return json.dumps(doc).encode()


def add_view(doc: dict[str, Any], bin_data: bytes, data: bytes, **extra: Any) -> tuple[int, bytes]:
    """Append `data` (4-byte aligned) as a new bufferView; returns its index and the new BIN."""
    bin_data += b"\0" * (-len(bin_data) % 4)
    doc["bufferViews"].append({"buffer": 0, "byteOffset": len(bin_data),
                               "byteLength": len(data), **extra})
    bin_data += data
    doc["buffers"][0]["byteLength"] = len(bin_data)
    return len(doc["bufferViews"]) - 1, bin_data


def add_accessor(doc: dict[str, Any], **fields: Any) -> int:
    doc["accessors"].append(fields)
    return len(doc["accessors"]) - 1
