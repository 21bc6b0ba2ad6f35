"""Load-time validation of a glTF document: every count, offset and stride against the bytes."""

from __future__ import annotations

import base64
import binascii
import struct
from collections.abc import Callable
from typing import Any

from arfsec._internal import strictjson
from arfsec.codec._gltf_model import (
    _CHUNK_BIN,
    _CHUNK_JSON,
    _INDEX_TYPES,
    _TYPE_SHAPES,
    _UNSUPPORTED_REQUIRED,
    AccessorInfo,
    Warn,
    _Fields,
    _SparseInfo,
)
from arfsec.codec.tensor import COMPONENT_DTYPES
from arfsec.errors import GltfError, JsonError, LimitExceeded
from arfsec.limits import Limits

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




# --- material / primitive agreement ---------------------------------------------------------


def _texture_infos(value: Any, path: str, out: list[tuple[str, int]]) -> None:
    """(path, texCoord) of every textureInfo in a material subtree (core and extensions)."""
    if isinstance(value, dict):
        for k, v in value.items():
            if k.endswith("Texture") and isinstance(v, dict) and "index" in v:
                tc = v.get("texCoord", 0)
                ext = v.get("extensions")
                tt = ext.get("KHR_texture_transform") if isinstance(ext, dict) else None
                if isinstance(tt, dict) and "texCoord" in tt:  # the transform's set overrides
                    tc = tt["texCoord"]
                if isinstance(tc, int) and not isinstance(tc, bool):
                    out.append((f"{path}.{k}", tc))
            _texture_infos(v, f"{path}.{k}", out)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _texture_infos(v, f"{path}[{i}]", out)


def texcoord_mismatches(doc: dict[str, Any]) -> list[tuple[str, str]]:
    """(JSON path, message) for every material texture whose `texCoord` names a TEXCOORD set
    the primitive using the material does not have.

    The Khronos validator refuses such a file (MESH_PRIMITIVE_TOO_FEW_TEXCOORDS); a loaded
    asset may still have it (readers fall back to set 0), so strict package validation and the
    importer ask for it here rather than `load_gltf` refusing it.
    """
    materials = doc.get("materials") or []
    infos: dict[int, list[tuple[str, int]]] = {}
    out: list[tuple[str, str]] = []
    for m, mesh in enumerate(doc.get("meshes") or []):
        for p, prim in enumerate(mesh.get("primitives") or []):
            mat = prim.get("material")
            if not isinstance(mat, int) or isinstance(mat, bool) or not 0 <= mat < len(materials):
                continue
            if mat not in infos:
                infos[mat] = []
                _texture_infos(materials[mat], f"materials[{mat}]", infos[mat])
            attrs = prim.get("attributes") or {}
            for where, tc in infos[mat]:
                if f"TEXCOORD_{tc}" not in attrs:
                    out.append((f"meshes[{m}].primitives[{p}].material",
                                f"{where} reads TEXCOORD_{tc}, which meshes[{m}].primitives[{p}] does not have"))
    return out
