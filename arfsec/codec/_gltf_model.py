"""glTF data the reader hands out, and the typed JSON getters that name a path on failure."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from arfsec.errors import GltfError, LimitExceeded

GLB_MAGIC = b"glTF"
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942

#: accessor.type -> (columns, rows). Vectors are one column.
_TYPE_SHAPES: dict[str, tuple[int, int]] = {
    "SCALAR": (1, 1),
    "VEC2": (1, 2),
    "VEC3": (1, 3),
    "VEC4": (1, 4),
    "MAT2": (2, 2),
    "MAT3": (3, 3),
    "MAT4": (4, 4),
}
_INDEX_TYPES = (5121, 5123, 5125)
# Extensions that replace accessor data: without decoding them we would return zeros or
# the uncompressed fallback silently, so a file that *requires* them is refused.
_UNSUPPORTED_REQUIRED = frozenset({"KHR_draco_mesh_compression", "EXT_meshopt_compression"})

Warn = Callable[[str], None]



# --- public data -----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class AccessorInfo:
    """An accessor after validation: everything needed to decode it without rechecking.

    `byte_start` is absolute within the buffer; `stride` is the effective stride (the
    bufferView's `byteStride`, or the element size when tightly packed). `col_stride` is the
    byte distance between matrix columns, which glTF pads to 4 bytes for small components.
    """

    index: int
    component_type: int
    type: str
    count: int
    normalized: bool
    buffer: int | None
    byte_start: int
    stride: int
    element_size: int
    columns: int
    rows: int
    col_stride: int
    sparse: _SparseInfo | None

    @property
    def components(self) -> int:
        return self.columns * self.rows


@dataclass(frozen=True, slots=True)
class _SparseInfo:
    count: int
    index_type: int
    indices_buffer: int
    indices_start: int
    values_buffer: int
    values_start: int


@dataclass(eq=False, slots=True)
class Primitive:
    """One decoded mesh primitive. Arrays are fresh copies the caller may modify.

    Morph targets hold *displacements* (glTF semantics), keyed by attribute name
    (`POSITION`, `NORMAL`, `TANGENT`, ...). `joints[k]`/`weights[k]` are `JOINTS_k`/
    `WEIGHTS_k`. `attributes` keeps every accessor index so others (COLOR_0, TANGENT,
    TEXCOORD_1) can be decoded with `GltfAsset.accessor`.
    """

    positions: npt.NDArray[np.float32]
    normals: npt.NDArray[np.float32] | None
    uvs: npt.NDArray[np.float32] | None
    indices: npt.NDArray[np.uint32] | None
    joints: list[npt.NDArray[np.unsignedinteger[Any]]]
    weights: list[npt.NDArray[np.float32]]
    targets: list[dict[str, npt.NDArray[np.float32]]]
    mode: int
    material: int | None
    attributes: dict[str, int] = field(default_factory=dict)

    @property
    def vertex_count(self) -> int:
        return int(self.positions.shape[0])


@dataclass(frozen=True, slots=True)
class GltfImage:
    """An image as the glTF declares it. `data` holds the bytes when they are inside the file
    (bufferView or `data:` URI); an external `uri` is left for the caller to resolve, so
    that the container decides which paths are safe."""

    index: int
    name: str | None
    mime_type: str | None
    uri: str | None
    data: bytes | None


# --- JSON field access with paths ----------------------------------------------------------


class _Fields:
    """Typed getters that name the JSON path of what is wrong."""

    def __init__(self, where: str | None) -> None:
        self.where = where
        self.at = f"{where}: " if where else ""

    def loc(self, path: str) -> str:
        """Where a limit was hit: `entry#json.path`, short enough for a LimitExceeded."""
        return f"{self.where}#{path}" if self.where else path

    def fail(self, path: str, message: str) -> GltfError:
        return GltfError(f"{self.at}{path}: {message}", path=path)

    def obj(self, value: Any, path: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(path, f"must be an object, not {type(value).__name__}")
        return value

    def array(self, parent: dict[str, Any], key: str, path: str,
              maximum: int | None = None, limit: str = "") -> list[Any]:
        value = parent.get(key, [])
        if not isinstance(value, list):
            raise self.fail(f"{path}{key}", f"must be an array, not {type(value).__name__}")
        if maximum is not None and len(value) > maximum:
            raise LimitExceeded(limit, len(value), maximum, self.loc(f"{path}{key}"))
        return value

    def int_(self, parent: dict[str, Any], key: str, path: str, *,
             default: int | None = None, minimum: int = 0) -> int:
        value = parent.get(key)
        if value is None:
            if default is None:
                raise self.fail(f"{path}.{key}", "is required")
            return default
        if not isinstance(value, int) or isinstance(value, bool):
            raise self.fail(f"{path}.{key}", f"must be an integer, not {value!r}")
        if value < minimum:
            raise self.fail(f"{path}.{key}", f"must be >= {minimum}, not {value}")
        return value

    def index(self, parent: dict[str, Any], key: str, path: str, size: int, what: str,
              *, required: bool = False) -> int | None:
        if key not in parent and not required:
            return None
        return self.check_index(parent.get(key), f"{path}.{key}", size, what)

    def check_index(self, value: Any, path: str, size: int, what: str) -> int:
        if not isinstance(value, int) or isinstance(value, bool):
            raise self.fail(path, f"must be an index into {what}, not {value!r}")
        if not 0 <= value < size:
            raise self.fail(path, f"index {value} is outside {what} (0..{size - 1})"
                            if size else f"index {value} but there are no {what}")
        return value

    def str_(self, parent: dict[str, Any], key: str, path: str) -> str | None:
        value = parent.get(key)
        if value is not None and not isinstance(value, str):
            raise self.fail(f"{path}.{key}", f"must be a string, not {value!r}")
        return value

    def numbers(self, parent: dict[str, Any], key: str, path: str, length: int) -> None:
        value = parent.get(key)
        if value is None:
            return
        if (not isinstance(value, list) or len(value) != length
                or not all(isinstance(v, int | float) and not isinstance(v, bool)
                           for v in value)):
            raise self.fail(f"{path}.{key}", f"must be {length} numbers")


