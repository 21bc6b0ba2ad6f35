"""glTF 2.0 reader (GLB and .gltf JSON) that checks every offset before it reads a byte.

A GLB from a package is hostile input: each count, offset and stride in its JSON is checked
against the bytes that are really there *at load time*, before any accessor is decoded, and
every count is compared with the limits before anything is allocated. So a `GltfAsset` that
exists has in-bounds accessors, a tree-shaped node graph and resolved buffers; decoding an
accessor can then only fail on its data (sparse indices, primitive index bounds).

Layout: the data classes live in `_gltf_model`, every load-time check in
`_gltf_validate`; this module holds the asset and its decoders.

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

from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

from arfsec.codec._gltf_model import _INDEX_TYPES, GLB_MAGIC, AccessorInfo, GltfImage, Primitive, Warn, _Fields
from arfsec.codec._gltf_validate import _decode_text, _loads_strict, _parse_data_uri, _split_glb, _Validator
from arfsec.codec.tensor import COMPONENT_DTYPES
from arfsec.errors import LimitExceeded
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = [
    "GLB_MAGIC",
    "AccessorInfo",
    "GltfAsset",
    "GltfImage",
    "Primitive",
    "load_gltf",
]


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
        budget: _Budget | None = None,
    ) -> None:
        self.json = doc
        self.buffers = buffers
        self._accessors = accessors
        self._limits = limits
        self._warn = warn
        self._f = _Fields(where)
        self._budget = budget if budget is not None else _Budget(limits, 0, where)

    @property
    def decoded_bytes(self) -> int:
        """Bytes decoded from this asset so far (every accessor decode counts, repeats too)."""
        return self._budget.used

    @property
    def planned_bytes(self) -> int:
        """What decoding every accessor once and every mesh primitive costs (checked at load)."""
        return self._budget.planned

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
        self._budget.charge(_decoded_size(info), f"accessors[{index}]")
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


def _decoded_size(info: AccessorInfo) -> int:
    return info.count * info.components * (4 if info.normalized else COMPONENT_DTYPES[info.component_type].itemsize)


class _Budget:
    """Decoded bytes of one asset against `max_gltf_decoded_bytes` and `max_gltf_expansion`.

    The plan (every accessor once, plus every further decode a mesh primitive makes of a shared
    accessor) is checked at load, before any array exists; each decode is then charged, so a
    caller that decodes the same accessor again and again meets the same ceiling.
    """

    def __init__(self, limits: Limits, input_size: int, where: str | None) -> None:
        self.limits = limits
        self.input_size = input_size
        self.where = where
        self.used = 0
        self.planned = 0
        self.ceiling = limits.max_gltf_decoded_bytes
        if limits.max_gltf_expansion * input_size < limits.max_gltf_decoded_bytes:
            self.ceiling = max(limits.expansion_exempt_below, int(limits.max_gltf_expansion * input_size))

    def _check(self, total: int, at: str) -> None:
        if total <= self.ceiling:
            return
        loc = f"{self.where}#{at}" if self.where else at
        if total > self.limits.max_gltf_decoded_bytes:
            raise LimitExceeded("max_gltf_decoded_bytes", total, self.limits.max_gltf_decoded_bytes, loc)
        ratio = round(total / max(self.input_size, 1), 1)
        raise LimitExceeded("max_gltf_expansion", ratio, self.limits.max_gltf_expansion,
                            f"{loc} ({total} bytes decoded from {self.input_size})")

    def plan(self, accessors: list[AccessorInfo], doc: dict[str, Any]) -> None:
        uses = [1] * len(accessors)  # every accessor may be decoded once (skins, animations, importers)
        seen = [False] * len(accessors)
        for mesh in doc.get("meshes", []):
            for prim in mesh["primitives"]:
                refs = list(prim["attributes"].values())
                if "indices" in prim:
                    refs.append(prim["indices"])
                for target in prim.get("targets", []):
                    refs.extend(target.values())
                for acc in refs:
                    if seen[acc]:
                        uses[acc] += 1
                    seen[acc] = True
        self.planned = sum(n * _decoded_size(a) for n, a in zip(uses, accessors, strict=True))
        self._check(self.planned, "accessors")

    def charge(self, n: int, at: str) -> None:
        self._check(self.used + n, at)
        self.used += n


def _normalize(arr: npt.NDArray[Any], component_type: int) -> npt.NDArray[np.float32]:
    """glTF 2.0 section 3.11: unsigned c / (2^n - 1), signed max(c / (2^(n-1) - 1), -1)."""
    scale = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}[component_type]
    out = arr.astype(np.float32) / np.float32(scale)
    if component_type in (5120, 5122):
        np.maximum(out, np.float32(-1.0), out=out)
    return out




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
        LimitExceeded: size, count or depth above `limits`, before allocation; so is the total
            the asset would decode (`max_gltf_decoded_bytes`, `max_gltf_expansion`).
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
    budget = _Budget(limits, len(mv), where)
    budget.plan(accessors, doc)
    return GltfAsset(doc, buffers, accessors, where=where, limits=limits, warn=warn, budget=budget)
