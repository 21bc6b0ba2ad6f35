"""glTF 2.0 reader (GLB and .gltf JSON) that checks every offset before it reads a byte.

A GLB from a package is hostile input: each count, offset and stride in its JSON is checked
against the bytes that are really there *at load time*, before any accessor is decoded, and
every count is compared with the limits before anything is allocated. So a `GltfAsset` that
exists has in-bounds accessors, a tree-shaped node graph and resolved buffers; decoding an
accessor can then only fail on its data (sparse indices, primitive index bounds).

The reader stops at arrays: nodes, skins, animations and extensions (VRMC_vrm, ...) stay in
`GltfAsset.json` for the importer, which decodes any accessor by index (inverse bind
matrices, animation samplers) with `GltfAsset.accessor`.

Matrix accessors (MAT2/MAT3/MAT4) come back as `[count, N, N]` in glTF storage order, i.e.
column-major: `a[i, c, r]` is column `c`, row `r`. `a.transpose(0, 2, 1)` (or
`GltfAsset.matrices`) gives row-major matrices, the ARF convention (ARF.md section 1), and
`a.reshape(count, N * N)` gives glTF's 16 floats as written.

Example::

    asset = load_gltf(glb_bytes)
    prim = asset.mesh_primitives(0)[0]
    prim.positions.shape        # (V, 3) float32
    ibm = asset.matrices(asset.json["skins"][0]["inverseBindMatrices"])   # row-major
"""

from __future__ import annotations

import base64
import binascii
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from arfsec._internal import strictjson
from arfsec.codec.tensor import COMPONENT_DTYPES
from arfsec.errors import GltfError, JsonError, LimitExceeded
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = [
    "GLB_MAGIC",
    "AccessorInfo",
    "GltfAsset",
    "GltfImage",
    "Primitive",
    "load_gltf",
]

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


# --- strict JSON ---------------------------------------------------------------------------


def _loads_strict(text: str, limits: Limits, where: str | None) -> Any:
    """Duplicate keys, NaN/Infinity and overflowing numbers are refused: two readers of the
    same GLB must not see different documents."""
    try:
        return strictjson.loads(text, limits=limits)
    except JsonError as e:
        at = f"{where}: " if where else ""
        raise GltfError(f"{at}invalid glTF JSON: {e.message}") from e
    except ValueError as e:
        # strictjson's key scan lets json's own error through for a key with an invalid
        # escape (e.g. "a\q"); it is still malformed input, not a crash.
        at = f"{where}: " if where else ""
        raise GltfError(f"{at}invalid glTF JSON: {e}") from e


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


# --- container parsing ---------------------------------------------------------------------


def _split_glb(mv: memoryview, f: _Fields, limits: Limits) -> tuple[memoryview, memoryview | None]:
    """JSON and BIN chunk payloads; lengths checked against the bytes actually present."""
    size = len(mv)
    if size < 12:
        raise f.fail("GLB", f"header truncated: {size} bytes where 12 are needed")
    _magic, version, length = struct.unpack_from("<4sII", mv, 0)
    if version != 2:
        raise f.fail("GLB", f"version {version} at byte offset 4; only version 2 is supported")
    if length != size:
        raise f.fail("GLB", f"header declares {length} bytes at byte offset 8 but the data "
                            f"has {size}")
    offset = 12
    json_chunk: memoryview | None = None
    bin_chunk: memoryview | None = None
    k = 0
    while offset < size:
        if size - offset < 8:
            raise f.fail("GLB", f"chunk {k} header at byte offset {offset} is truncated "
                                f"({size - offset} bytes left, 8 needed)")
        clen, ctype = struct.unpack_from("<II", mv, offset)
        start = offset + 8
        if clen > size - start:
            raise f.fail("GLB", f"chunk {k} at byte offset {offset} declares {clen} bytes but "
                                f"only {size - start} remain")
        if clen % 4:
            raise f.fail("GLB", f"chunk {k} at byte offset {offset} has length {clen}, not a "
                                "multiple of 4 (chunks must be padded)")
        payload = mv[start:start + clen]
        if k == 0:
            if ctype != _CHUNK_JSON:
                raise f.fail("GLB", f"first chunk at byte offset 12 has type 0x{ctype:08x}, "
                                    "not JSON")
            if clen > limits.max_json_size:
                raise LimitExceeded("max_json_size", clen, limits.max_json_size,
                                    f.loc("GLB JSON chunk"))
            json_chunk = payload
        elif ctype == _CHUNK_JSON:
            raise f.fail("GLB", f"second JSON chunk at byte offset {offset}")
        elif ctype == _CHUNK_BIN:
            if k != 1:
                raise f.fail("GLB", f"BIN chunk at byte offset {offset} must directly follow "
                                    "the JSON chunk")
            bin_chunk = payload
        # Unknown chunk types are skipped, as the spec requires.
        offset = start + clen
        k += 1
    if json_chunk is None:
        raise f.fail("GLB", "no JSON chunk")
    return json_chunk, bin_chunk


def _decode_text(raw: memoryview | bytes, f: _Fields, what: str) -> str:
    try:
        text = bytes(raw).decode("utf-8")
    except UnicodeDecodeError as e:
        raise f.fail(what, f"is not UTF-8 (byte offset {e.start})") from e
    # The spec forbids writing a BOM but lets readers ignore one.
    return text.removeprefix("\ufeff")


def _parse_data_uri(uri: str, f: _Fields, path: str) -> tuple[str | None, bytes]:
    """(media type, bytes) of a base64 `data:` URI; strict base64, no whitespace."""
    comma = uri.find(",")
    if comma < 0:
        raise f.fail(path, "data: URI has no ','")
    header = uri[5:comma]
    if not header.lower().endswith(";base64"):
        raise f.fail(path, "data: URI is not base64 (glTF embeds buffers as base64)")
    media = header[: -len(";base64")] or None
    try:
        return media, base64.b64decode(uri[comma + 1:], validate=True)
    except (binascii.Error, ValueError) as e:
        raise f.fail(path, f"data: URI is not valid base64 ({e})") from e


# --- the asset -----------------------------------------------------------------------------


class GltfAsset:
    """A validated glTF document with its buffers; decode accessors on demand.

    Build it with `load_gltf`. `json` is the parsed document as written (never modified).
    """

    def __init__(
        self,
        doc: dict[str, Any],
        buffers: list[memoryview],
        accessors: list[AccessorInfo],
        *,
        where: str | None,
        limits: Limits,
        warn: Warn | None,
    ) -> None:
        self.json = doc
        self.buffers = buffers
        self._accessors = accessors
        self._limits = limits
        self._warn = warn
        self._f = _Fields(where)

    # -- accessors -------------------------------------------------------------------------

    @property
    def accessor_count(self) -> int:
        return len(self._accessors)

    def accessor_info(self, index: int) -> AccessorInfo:
        self._f.check_index(index, "accessors", len(self._accessors), "accessors")
        return self._accessors[index]

    def accessor(self, index: int) -> npt.NDArray[Any]:
        """Decode accessor `index` into a new array.

        Shape: `[count]` for SCALAR, `[count, n]` for VECn, `[count, N, N]` column-major for
        MATn (see the module docstring). dtype: the componentType's, or float32 when
        `normalized` (glTF's formulas, e.g. `max(c / 127, -1)` for int8).

        Raises:
            GltfError: sparse indices out of range or not increasing.
        """
        info = self.accessor_info(index)
        dtype = COMPONENT_DTYPES[info.component_type]
        if info.buffer is None:
            out = np.zeros((info.count, info.columns, info.rows), dtype=dtype)
        else:
            out = self._elements(info, self.buffers[info.buffer], info.byte_start,
                                 info.count, info.stride)
        if info.sparse is not None:
            self._apply_sparse(info, out)
        if info.normalized:
            out = _normalize(out, info.component_type)
        if info.type == "SCALAR":
            return out.reshape(info.count)
        if info.columns == 1:
            return out.reshape(info.count, info.rows)
        return out

    def matrices(self, index: int) -> npt.NDArray[Any]:
        """A MATn accessor as row-major `[count, N, N]` (the ARF convention)."""
        info = self.accessor_info(index)
        if info.columns == 1:
            raise self._f.fail(f"accessors[{index}]", f"is {info.type}, not a matrix")
        return np.ascontiguousarray(self.accessor(index).transpose(0, 2, 1))

    def _elements(self, info: AccessorInfo, buf: memoryview, start: int, count: int,
                  stride: int) -> npt.NDArray[Any]:
        dtype = COMPONENT_DTYPES[info.component_type]
        # np.ndarray re-checks that the strided extent lies inside `buf`.
        view: npt.NDArray[Any] = np.ndarray(
            shape=(count, info.columns, info.rows),
            dtype=dtype,
            buffer=buf,
            offset=start,
            strides=(stride, info.col_stride, dtype.itemsize),
        )
        return view.copy()

    def _apply_sparse(self, info: AccessorInfo, out: npt.NDArray[Any]) -> None:
        sp = info.sparse
        assert sp is not None
        path = f"accessors[{info.index}].sparse"
        idx_dtype = COMPONENT_DTYPES[sp.index_type]
        indices = np.frombuffer(self.buffers[sp.indices_buffer], dtype=idx_dtype,
                                count=sp.count, offset=sp.indices_start).astype(np.int64)
        if int(indices.max()) >= info.count:
            raise self._f.fail(path, f"index {int(indices.max())} is outside the accessor's "
                                     f"count {info.count}")
        if sp.count > 1 and not bool(np.all(np.diff(indices) > 0)):
            raise self._f.fail(path, "indices must strictly increase")
        values = self._elements(info, self.buffers[sp.values_buffer], sp.values_start,
                                sp.count, info.element_size)
        out[indices] = values

    # -- meshes ----------------------------------------------------------------------------

    def _float_attr(self, index: int, path: str, types: tuple[str, ...]) -> npt.NDArray[np.float32]:
        info = self.accessor_info(index)
        if info.type not in types:
            raise self._f.fail(path, f"accessor {index} is {info.type}, expected "
                                     f"{' or '.join(types)}")
        return self.accessor(index).astype(np.float32, copy=False)

    def mesh_primitives(self, mesh_index: int) -> list[Primitive]:
        """Decode every primitive of mesh `mesh_index`.

        Checks what the arrays must agree on: equal attribute counts, matching JOINTS/WEIGHTS
        sets, morph target counts, indices below the vertex count.

        Raises:
            GltfError: a primitive breaks one of those rules or lacks POSITION.
        """
        f = self._f
        meshes = self.json.get("meshes", [])
        f.check_index(mesh_index, "meshes", len(meshes), "meshes")
        out: list[Primitive] = []
        for p, prim in enumerate(meshes[mesh_index]["primitives"]):
            out.append(self._primitive(prim, f"meshes[{mesh_index}].primitives[{p}]"))
        return out

    def _primitive(self, prim: dict[str, Any], path: str) -> Primitive:
        f = self._f
        attrs: dict[str, int] = prim["attributes"]
        if "POSITION" not in attrs:
            raise f.fail(path, "has no POSITION attribute")
        positions = self._float_attr(attrs["POSITION"], f"{path}.attributes.POSITION", ("VEC3",))
        n = int(positions.shape[0])
        for name, acc in attrs.items():
            count = self._accessors[acc].count
            if count != n:
                raise f.fail(f"{path}.attributes.{name}",
                             f"has {count} elements where POSITION has {n}")
        normals = (self._float_attr(attrs["NORMAL"], f"{path}.attributes.NORMAL", ("VEC3",))
                   if "NORMAL" in attrs else None)
        uvs = (self._float_attr(attrs["TEXCOORD_0"], f"{path}.attributes.TEXCOORD_0", ("VEC2",))
               if "TEXCOORD_0" in attrs else None)
        joints, weights = self._skin_sets(attrs, path)
        mode = prim.get("mode", 4)
        indices = None
        if "indices" in prim:
            indices = self._indices(prim["indices"], n, f"{path}.indices")
        count = n if indices is None else int(indices.size)
        if mode == 4 and count % 3:
            raise f.fail(path, f"mode 4 (triangles) with {count} vertices referenced, not a "
                               "multiple of 3")
        targets: list[dict[str, npt.NDArray[np.float32]]] = []
        for t, target in enumerate(prim.get("targets", [])):
            decoded: dict[str, npt.NDArray[np.float32]] = {}
            for name, acc in target.items():
                tpath = f"{path}.targets[{t}].{name}"
                if self._accessors[acc].count != n:
                    raise f.fail(tpath, f"has {self._accessors[acc].count} elements where "
                                        f"POSITION has {n}")
                decoded[name] = self._float_attr(acc, tpath, ("VEC2", "VEC3", "VEC4"))
            targets.append(decoded)
        return Primitive(
            positions=positions,
            normals=normals,
            uvs=uvs,
            indices=indices,
            joints=joints,
            weights=weights,
            targets=targets,
            mode=mode,
            material=prim.get("material"),
            attributes=dict(attrs),
        )

    def _indices(self, acc: int, n: int, path: str) -> npt.NDArray[np.uint32]:
        info = self._accessors[acc]
        if info.type != "SCALAR" or info.component_type not in _INDEX_TYPES or info.normalized:
            raise self._f.fail(path, f"accessor {acc} must be SCALAR unsigned integer, not "
                                     f"{info.type} componentType {info.component_type}")
        indices = self.accessor(acc).astype(np.uint32, copy=False)
        if indices.size and int(indices.max()) >= n:
            bad = int(np.argmax(indices >= n))
            raise self._f.fail(path, f"index {int(indices[bad])} at position {bad} is not below "
                                     f"the vertex count {n}")
        return indices

    def _skin_sets(
        self, attrs: dict[str, int], path: str
    ) -> tuple[list[npt.NDArray[np.unsignedinteger[Any]]], list[npt.NDArray[np.float32]]]:
        f = self._f
        n_joint_sets = sum(1 for a in attrs if a.startswith("JOINTS_"))
        n_weight_sets = sum(1 for a in attrs if a.startswith("WEIGHTS_"))
        if n_joint_sets != n_weight_sets:
            raise f.fail(path, f"has {n_joint_sets} JOINTS sets but {n_weight_sets} WEIGHTS sets")
        joints: list[npt.NDArray[np.unsignedinteger[Any]]] = []
        weights: list[npt.NDArray[np.float32]] = []
        for k in range(n_joint_sets):
            jname, wname = f"JOINTS_{k}", f"WEIGHTS_{k}"
            if jname not in attrs or wname not in attrs:
                raise f.fail(path, f"JOINTS/WEIGHTS sets must be numbered 0..{n_joint_sets - 1}")
            jinfo, winfo = self._accessors[attrs[jname]], self._accessors[attrs[wname]]
            if jinfo.type != "VEC4" or jinfo.component_type not in _INDEX_TYPES or jinfo.normalized:
                raise f.fail(f"{path}.attributes.{jname}",
                             "must be VEC4 unsigned byte/short (not normalized)")
            if winfo.type != "VEC4" or not (winfo.component_type == 5126 or (
                    winfo.normalized and winfo.component_type in (5121, 5123))):
                raise f.fail(f"{path}.attributes.{wname}",
                             "must be VEC4 float or normalized unsigned byte/short")
            j = self.accessor(attrs[jname])
            joints.append(j.astype(np.uint16) if j.dtype == np.uint8 else j)
            weights.append(self.accessor(attrs[wname]).astype(np.float32, copy=False))
        return joints, weights

    def morph_target_names(self, mesh_index: int) -> list[str] | None:
        """`mesh.extras.targetNames` when it is a list of strings of the right length."""
        meshes = self.json.get("meshes", [])
        self._f.check_index(mesh_index, "meshes", len(meshes), "meshes")
        mesh = meshes[mesh_index]
        extras = mesh.get("extras")
        names = extras.get("targetNames") if isinstance(extras, dict) else None
        if names is None:
            return None
        n_targets = len(mesh["primitives"][0].get("targets", []))
        if (not isinstance(names, list) or len(names) != n_targets
                or not all(isinstance(s, str) for s in names)):
            if self._warn is not None:
                self._warn(f"{self._f.at}meshes[{mesh_index}].extras.targetNames is not "
                           f"{n_targets} strings; ignored")
            return None
        return list(names)

    # -- images ----------------------------------------------------------------------------

    def images(self) -> list[GltfImage]:
        """Every image, with embedded bytes extracted and external URIs left unresolved."""
        out: list[GltfImage] = []
        views = self.json.get("bufferViews", [])
        for i, img in enumerate(self.json.get("images", [])):
            uri = img.get("uri")
            mime = img.get("mimeType")
            data: bytes | None = None
            if "bufferView" in img:
                bv = views[img["bufferView"]]
                start = bv.get("byteOffset", 0)
                data = bytes(self.buffers[bv["buffer"]][start:start + bv["byteLength"]])
            elif uri is not None and uri.startswith("data:"):
                media, data = _parse_data_uri(uri, self._f, f"images[{i}].uri")
                mime = mime or media
                uri = None
            out.append(GltfImage(i, img.get("name"), mime, uri, data))
        return out


def _normalize(arr: npt.NDArray[Any], component_type: int) -> npt.NDArray[np.float32]:
    """glTF 2.0 section 3.11: unsigned c / (2^n - 1), signed max(c / (2^(n-1) - 1), -1)."""
    scale = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}[component_type]
    out = arr.astype(np.float32) / np.float32(scale)
    if component_type in (5120, 5122):
        np.maximum(out, np.float32(-1.0), out=out)
    return out


# --- validation ----------------------------------------------------------------------------


class _Validator:
    """Checks the document top-down, in dependency order: buffers, views, accessors, then
    what references them. Each step may rely on the previous ones."""

    def __init__(self, doc: dict[str, Any], f: _Fields, limits: Limits, warn: Warn | None):
        self.doc = doc
        self.f = f
        self.limits = limits
        self.warn = warn

    def arr(self, key: str, maximum: int | None = None, limit: str = "") -> list[dict[str, Any]]:
        cap = maximum if maximum is not None else self.limits.max_collection_items
        items = self.f.array(self.doc, key, "", cap, limit or "max_collection_items")
        for i, item in enumerate(items):
            self.f.obj(item, f"{key}[{i}]")
        return items

    def asset_and_extensions(self) -> None:
        f = self.f
        asset = f.obj(self.doc.get("asset"), "asset")
        version = f.str_(asset, "version", "asset")
        if version is None:
            raise f.fail("asset.version", "is required")
        if version.split(".")[0] != "2":
            raise f.fail("asset.version", f"is {version!r}; only glTF 2.x is supported")
        required = f.array(self.doc, "extensionsRequired", "")
        bad = sorted(set(required) & _UNSUPPORTED_REQUIRED)
        if bad:
            raise f.fail("extensionsRequired", f"needs {', '.join(bad)}, which arfsec does not "
                                               "decode")
        if required and self.warn is not None:
            self.warn(f"{f.at}extensionsRequired lists {sorted(map(str, required))}; arfsec "
                      "reads the core data only")

    def buffers(self, bin_chunk: memoryview | None,
                resolve_uri: Callable[[str], bytes] | None) -> list[memoryview]:
        f = self.f
        out: list[memoryview] = []
        for i, b in enumerate(self.arr("buffers")):
            path = f"buffers[{i}]"
            length = f.int_(b, "byteLength", path, minimum=1)
            if length > self.limits.max_glb_size:
                raise LimitExceeded("max_glb_size", length, self.limits.max_glb_size,
                                    f.loc(f"{path}.byteLength"))
            uri = f.str_(b, "uri", path)
            if uri is None:
                if i != 0 or bin_chunk is None:
                    raise f.fail(path, "has no uri and there is no GLB BIN chunk for it")
                data: memoryview = bin_chunk
                source = "GLB BIN chunk"
            elif uri.startswith("data:"):
                data = memoryview(_parse_data_uri(uri, f, f"{path}.uri")[1])
                source = "data: URI"
            elif resolve_uri is None:
                raise f.fail(f"{path}.uri", f"refers to external {uri!r} and no resolver was "
                                            "given")
            else:
                data = memoryview(resolve_uri(uri)).cast("B")
                source = f"external {uri!r}"
            if len(data) < length:
                raise f.fail(path, f"{source} holds {len(data)} bytes, shorter than the "
                                   f"declared byteLength {length}")
            # GLB may pad BIN by up to 3 bytes; anything else extra is reported, then ignored.
            slack = 3 if uri is None else 0
            if len(data) - length > slack and self.warn is not None:
                self.warn(f"{f.at}{path}: {source} holds {len(data)} bytes, "
                          f"{len(data) - length} more than byteLength {length}; extra ignored")
            out.append(data[:length])
        bin_unused = bin_chunk is not None and (not out or self.doc["buffers"][0].get("uri"))
        if bin_unused and self.warn is not None:
            self.warn(f"{f.at}GLB BIN chunk is not used by buffers[0]; ignored")
        return out

    def buffer_views(self, buffers: list[memoryview]) -> list[dict[str, Any]]:
        f = self.f
        views = self.arr("bufferViews")
        for i, bv in enumerate(views):
            path = f"bufferViews[{i}]"
            buf = f.index(bv, "buffer", path, len(buffers), "buffers", required=True)
            assert buf is not None
            offset = f.int_(bv, "byteOffset", path, default=0)
            length = f.int_(bv, "byteLength", path, minimum=1)
            if offset + length > len(buffers[buf]):
                raise f.fail(path, f"bytes {offset}..{offset + length} lie past the end of "
                                   f"buffers[{buf}] ({len(buffers[buf])} bytes)")
            if "byteStride" in bv:
                stride = f.int_(bv, "byteStride", path, minimum=4)
                if stride > 252 or stride % 4:
                    raise f.fail(f"{path}.byteStride",
                                 f"is {stride}; it must be a multiple of 4 in 4..252")
        return views

    def accessors(self, views: list[dict[str, Any]]) -> list[AccessorInfo]:
        f = self.f
        out: list[AccessorInfo] = []
        for i, acc in enumerate(self.arr("accessors")):
            out.append(self._accessor(i, acc, views, f))
        return out

    def _accessor(self, i: int, acc: dict[str, Any], views: list[dict[str, Any]],
                  f: _Fields) -> AccessorInfo:
        path = f"accessors[{i}]"
        ct = f.int_(acc, "componentType", path)
        if ct not in COMPONENT_DTYPES:
            raise f.fail(f"{path}.componentType", f"{ct} is not a glTF componentType")
        type_ = f.str_(acc, "type", path)
        if type_ not in _TYPE_SHAPES:
            raise f.fail(f"{path}.type", f"{type_!r} is not SCALAR, VEC2-4 or MAT2-4")
        columns, rows = _TYPE_SHAPES[type_]
        count = f.int_(acc, "count", path, minimum=1)
        # Counts first, before anything is sized from them.
        if count > self.limits.max_gltf_accessor_count:
            raise LimitExceeded("max_gltf_accessor_count", count,
                                self.limits.max_gltf_accessor_count, f.loc(f"{path}.count"))
        normalized = acc.get("normalized", False)
        if not isinstance(normalized, bool):
            raise f.fail(f"{path}.normalized", f"must be a boolean, not {normalized!r}")
        if normalized and ct in (5125, 5126):
            raise f.fail(f"{path}.normalized", f"is not allowed for componentType {ct}")
        comp = COMPONENT_DTYPES[ct].itemsize
        out_item = 4 if normalized else comp
        decoded = count * columns * rows * out_item
        if decoded > self.limits.max_gltf_accessor_bytes:
            raise LimitExceeded("max_gltf_accessor_bytes", decoded,
                                self.limits.max_gltf_accessor_bytes, f.loc(path))
        # Matrix columns start on 4-byte boundaries (glTF 2.0 section 3.6.2.4).
        col_stride = rows * comp if columns == 1 else -(-rows * comp // 4) * 4
        element = col_stride * columns
        buffer: int | None = None
        start = 0
        stride = element
        view_index = f.index(acc, "bufferView", path, len(views), "bufferViews")
        if view_index is not None:
            bv = views[view_index]
            buffer = bv["buffer"]
            offset = f.int_(acc, "byteOffset", path, default=0)
            start = bv.get("byteOffset", 0) + offset
            if start % comp:
                raise f.fail(f"{path}.byteOffset", f"bufferView offset + byteOffset = {start} is "
                                                   f"not a multiple of the component size {comp}")
            stride = bv.get("byteStride", element)
            if stride < element:
                raise f.fail(path, f"bufferViews[{view_index}].byteStride {stride} is smaller "
                                   f"than the {type_} element size {element}")
            if stride % comp:
                raise f.fail(path, f"bufferViews[{view_index}].byteStride {stride} is not a "
                                   f"multiple of the component size {comp}")
            need = offset + stride * (count - 1) + element
            if need > bv["byteLength"]:
                raise f.fail(path, f"count {count} x stride {stride} from byteOffset {offset} "
                                   f"needs {need} bytes, past the end of bufferViews"
                                   f"[{view_index}] ({bv['byteLength']} bytes)")
        sparse = None
        if "sparse" in acc:
            sparse = self._sparse(f.obj(acc["sparse"], f"{path}.sparse"), f"{path}.sparse",
                                  count, element, comp, views)
        return AccessorInfo(i, ct, type_, count, normalized, buffer, start, stride, element,
                            columns, rows, col_stride, sparse)

    def _sparse(self, sp: dict[str, Any], path: str, count: int, element: int, comp: int,
                views: list[dict[str, Any]]) -> _SparseInfo:
        f = self.f
        n = f.int_(sp, "count", path, minimum=1)
        if n > count:
            raise f.fail(f"{path}.count", f"{n} exceeds the accessor's count {count}")
        ind = f.obj(sp.get("indices"), f"{path}.indices")
        val = f.obj(sp.get("values"), f"{path}.values")
        ict = f.int_(ind, "componentType", f"{path}.indices")
        if ict not in _INDEX_TYPES:
            raise f.fail(f"{path}.indices.componentType", f"{ict} is not 5121, 5123 or 5125")
        spans = []
        for part, obj, size, align in (("indices", ind, COMPONENT_DTYPES[ict].itemsize, None),
                                       ("values", val, element, comp)):
            ppath = f"{path}.{part}"
            vi = f.index(obj, "bufferView", ppath, len(views), "bufferViews", required=True)
            assert vi is not None
            bv = views[vi]
            offset = f.int_(obj, "byteOffset", ppath, default=0)
            start = bv.get("byteOffset", 0) + offset
            if start % (align or size):
                raise f.fail(f"{ppath}.byteOffset", f"start {start} is misaligned")
            if offset + n * size > bv["byteLength"]:
                raise f.fail(ppath, f"{n} elements of {size} bytes from byteOffset {offset} lie "
                                    f"past the end of bufferViews[{vi}] ({bv['byteLength']} "
                                    "bytes)")
            spans.append((bv["buffer"], start))
        return _SparseInfo(n, ict, spans[0][0], spans[0][1], spans[1][0], spans[1][1])

    def meshes(self, accessors: list[AccessorInfo]) -> None:
        f = self.f
        n_acc = len(accessors)
        n_mat = len(self.arr("materials"))
        for m, mesh in enumerate(self.arr("meshes")):
            prims = f.array(mesh, "primitives", f"meshes[{m}].")
            if not prims:
                raise f.fail(f"meshes[{m}].primitives", "must not be empty")
            n_targets = None
            for p, prim in enumerate(prims):
                path = f"meshes[{m}].primitives[{p}]"
                f.obj(prim, path)
                attrs = f.obj(prim.get("attributes"), f"{path}.attributes")
                for name, acc in attrs.items():
                    f.check_index(acc, f"{path}.attributes.{name}", n_acc, "accessors")
                f.index(prim, "indices", path, n_acc, "accessors")
                f.index(prim, "material", path, n_mat, "materials")
                mode = f.int_(prim, "mode", path, default=4)
                if mode > 6:
                    raise f.fail(f"{path}.mode", f"{mode} is not a primitive mode (0..6)")
                targets = f.array(prim, "targets", f"{path}.")
                for t, target in enumerate(targets):
                    for name, acc in f.obj(target, f"{path}.targets[{t}]").items():
                        f.check_index(acc, f"{path}.targets[{t}].{name}", n_acc, "accessors")
                if n_targets is not None and len(targets) != n_targets:
                    raise f.fail(path, f"has {len(targets)} morph targets where primitive 0 "
                                       f"has {n_targets}")
                n_targets = len(targets)
            weights = mesh.get("weights")
            if weights is not None and (not isinstance(weights, list)
                                        or len(weights) != n_targets):
                raise f.fail(f"meshes[{m}].weights", f"must hold {n_targets} numbers")

    def nodes(self, accessors: list[AccessorInfo]) -> None:
        f = self.f
        nodes = self.arr("nodes", self.limits.max_gltf_nodes, "max_gltf_nodes")
        n = len(nodes)
        n_mesh = len(self.doc.get("meshes", []))
        skins = self.arr("skins")
        parent = [-1] * n
        for i, node in enumerate(nodes):
            path = f"nodes[{i}]"
            for c, child in enumerate(f.array(node, "children", f"{path}.")):
                f.check_index(child, f"{path}.children[{c}]", n, "nodes")
                if parent[child] != -1 or child == i:
                    other = "itself" if child == i else f"also nodes[{parent[child]}]"
                    raise f.fail(f"{path}.children[{c}]", f"node {child} has a second parent "
                                                          f"({other}); the node graph must be "
                                                          "a tree")
                parent[child] = i
            f.index(node, "mesh", path, n_mesh, "meshes")
            f.index(node, "skin", path, len(skins), "skins")
            f.numbers(node, "matrix", path, 16)
            f.numbers(node, "translation", path, 3)
            f.numbers(node, "rotation", path, 4)
            f.numbers(node, "scale", path, 3)
        # With one parent each, a node no root reaches sits on a cycle.
        reached = [False] * n
        stack = [i for i in range(n) if parent[i] == -1]
        while stack:
            i = stack.pop()
            reached[i] = True
            stack.extend(nodes[i].get("children", []))
        if not all(reached):
            first = reached.index(False)
            raise f.fail(f"nodes[{first}]", "is part of a cycle in the node graph")
        for s, scene in enumerate(self.arr("scenes")):
            for k, root in enumerate(f.array(scene, "nodes", f"scenes[{s}].")):
                f.check_index(root, f"scenes[{s}].nodes[{k}]", n, "nodes")
                if parent[root] != -1:
                    raise f.fail(f"scenes[{s}].nodes[{k}]", f"node {root} is not a root")
        f.index(self.doc, "scene", "", len(self.doc.get("scenes", [])), "scenes")
        for s, skin in enumerate(skins):
            path = f"skins[{s}]"
            joints = f.array(skin, "joints", f"{path}.")
            if not joints:
                raise f.fail(f"{path}.joints", "must not be empty")
            for k, j in enumerate(joints):
                f.check_index(j, f"{path}.joints[{k}]", n, "nodes")
            if len(set(joints)) != len(joints):
                raise f.fail(f"{path}.joints", "repeats a node")
            f.index(skin, "skeleton", path, n, "nodes")
            ibm = f.index(skin, "inverseBindMatrices", path, len(accessors), "accessors")
            if ibm is not None:
                info = accessors[ibm]
                if info.type != "MAT4" or info.component_type != 5126:
                    raise f.fail(f"{path}.inverseBindMatrices", f"accessor {ibm} must be float "
                                                                "MAT4")
                if info.count < len(joints):
                    raise f.fail(f"{path}.inverseBindMatrices",
                                 f"has {info.count} matrices for {len(joints)} joints")

    def animations(self, accessors: list[AccessorInfo]) -> None:
        f = self.f
        n_nodes = len(self.doc.get("nodes", []))
        for a, anim in enumerate(self.arr("animations")):
            path = f"animations[{a}]"
            samplers = f.array(anim, "samplers", f"{path}.")
            for s, sampler in enumerate(samplers):
                spath = f"{path}.samplers[{s}]"
                f.obj(sampler, spath)
                inp = f.index(sampler, "input", spath, len(accessors), "accessors", required=True)
                out = f.index(sampler, "output", spath, len(accessors), "accessors",
                              required=True)
                assert inp is not None and out is not None
                if accessors[inp].type != "SCALAR":
                    raise f.fail(f"{spath}.input", "must be a SCALAR accessor")
            for c, channel in enumerate(f.array(anim, "channels", f"{path}.")):
                cpath = f"{path}.channels[{c}]"
                f.obj(channel, cpath)
                f.index(channel, "sampler", cpath, len(samplers), "samplers", required=True)
                target = f.obj(channel.get("target"), f"{cpath}.target")
                f.index(target, "node", f"{cpath}.target", n_nodes, "nodes")
                f.str_(target, "path", f"{cpath}.target")

    def images_and_textures(self, views: list[dict[str, Any]]) -> None:
        f = self.f
        images = self.arr("images")
        for i, img in enumerate(images):
            path = f"images[{i}]"
            uri = f.str_(img, "uri", path)
            f.str_(img, "mimeType", path)
            f.str_(img, "name", path)
            has_view = f.index(img, "bufferView", path, len(views), "bufferViews") is not None
            if has_view == (uri is not None):
                raise f.fail(path, "must have exactly one of uri and bufferView")
            if uri is not None and uri.startswith("data:"):
                _parse_data_uri(uri, f, f"{path}.uri")
        samplers = self.arr("samplers")
        for t, tex in enumerate(self.arr("textures")):
            f.index(tex, "source", f"textures[{t}]", len(images), "images")
            f.index(tex, "sampler", f"textures[{t}]", len(samplers), "samplers")


def load_gltf(
    data: bytes | bytearray | memoryview,
    *,
    resolve_uri: Callable[[str], bytes] | None = None,
    limits: Limits = DEFAULT_LIMITS,
    where: str | None = None,
    warn: Warn | None = None,
) -> GltfAsset:
    """Parse and validate a GLB or a .gltf JSON document (told apart by the first bytes).

    Args:
        data: the whole file. GLB buffers stay zero-copy views of it.
        resolve_uri: returns the bytes of an external buffer URI, exactly as written in the
            JSON (still percent-encoded). It must refuse unsafe paths itself; without it an
            external buffer is an error. Images are never resolved here (see `images`).
        where: a name (entry path) to prefix every message with.
        warn: receives tolerated oddities (extra buffer bytes, unhandled required extensions).

    Raises:
        GltfError: anything malformed, with the JSON path or byte offset.
        LimitExceeded: size, count or depth above `limits`, before allocation.
    """
    mv = memoryview(data).cast("B") if not isinstance(data, bytes) else memoryview(data)
    f = _Fields(where)
    if len(mv) > limits.max_glb_size:
        raise LimitExceeded("max_glb_size", len(mv), limits.max_glb_size, where)
    head = bytes(mv[:4])
    bin_chunk: memoryview | None = None
    if head == GLB_MAGIC:
        json_chunk, bin_chunk = _split_glb(mv, f, limits)
        text = _decode_text(json_chunk, f, "GLB JSON chunk")
    elif bytes(mv[:64]).removeprefix(b"\xef\xbb\xbf").lstrip(b" \t\r\n").startswith(b"{"):
        text = _decode_text(mv, f, "glTF JSON")
    else:
        raise f.fail("glTF", f"neither GLB (magic {head!r}, expected {GLB_MAGIC!r}) nor glTF "
                             "JSON text")
    doc = _loads_strict(text, limits, where)
    if not isinstance(doc, dict):
        raise f.fail("$", "the glTF JSON root must be an object")
    v = _Validator(doc, f, limits, warn)
    v.asset_and_extensions()
    buffers = v.buffers(bin_chunk, resolve_uri)
    views = v.buffer_views(buffers)
    accessors = v.accessors(views)
    v.meshes(accessors)
    v.nodes(accessors)
    v.animations(accessors)
    v.images_and_textures(views)
    return GltfAsset(doc, buffers, accessors, where=where, limits=limits, warn=warn)
