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
with `write_glb`. A whole scene (the glTF exporter's output) adds `NodeData` (a node tree
with TRS or matrices), `SkinData` (joints and inverse bind matrices) and `AnimationData`
(samplers and channels, morph `weights` channels included); matrices are given row-major,
the arfsec convention, and written column-major as glTF stores them.
"""

from __future__ import annotations

import json
import re
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "GENERATOR",
    "AnimationData",
    "ChannelData",
    "ImageData",
    "MeshData",
    "NodeData",
    "PrimitiveData",
    "SamplerData",
    "SkinData",
    "assemble_glb",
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
    #: Further vertex attributes by glTF name: `TEXCOORD_<n>` ([V, 2], n >= 1: set 0 is
    #: `uvs`), `COLOR_<n>` ([V, 3] or [V, 4], linear RGB(A)), `TANGENT` ([V, 4], xyz unit,
    #: w = +-1). Written as float32 in name order.
    attributes: Mapping[str, npt.ArrayLike] = field(default_factory=dict)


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


@dataclass(eq=False)
class NodeData:
    """One scene node. Give TRS (`rotation` as [x, y, z, w]) or `matrix`, never both.

    `matrix` is a row-major 4x4 (translation in column 3, the arfsec convention); the writer
    transposes it to glTF's column-major 16 numbers. `weights` are the node's default morph
    weights (they override the mesh's).
    """

    name: str | None = None
    children: Sequence[int] = ()
    translation: npt.ArrayLike | None = None
    rotation: npt.ArrayLike | None = None
    scale: npt.ArrayLike | None = None
    matrix: npt.ArrayLike | None = None
    mesh: int | None = None
    skin: int | None = None
    weights: Sequence[float] | None = None
    extras: Mapping[str, Any] = field(default_factory=dict)
    #: Node extensions, written as given (their names belong in `extensions_used`).
    extensions: Mapping[str, Any] = field(default_factory=dict)


@dataclass(eq=False)
class SkinData:
    """A skin: joint node indices in joint order and their inverse bind matrices.

    `inverse_bind_matrices` is row-major `[J, 4, 4]` (or `[J, 16]`); None means identities,
    as glTF defines. `skeleton` is the common root node, when there is one.
    """

    joints: Sequence[int]
    inverse_bind_matrices: npt.ArrayLike | None = None
    skeleton: int | None = None
    name: str | None = None


@dataclass(eq=False)
class SamplerData:
    """Key times in seconds (`[n]`, strictly increasing, >= 0) and values: `[n, 3]` for
    translation/scale, `[n, 4]` unit quaternions for rotation, `[n, K]` (or flat `[n * K]`)
    for morph weights. CUBICSPLINE triples the values (in-tangent, value, out-tangent)."""

    input: npt.ArrayLike
    output: npt.ArrayLike
    interpolation: str = "LINEAR"


@dataclass(eq=False)
class ChannelData:
    sampler: int
    node: int
    path: str  # "translation" | "rotation" | "scale" | "weights"


@dataclass(eq=False)
class AnimationData:
    samplers: Sequence[SamplerData]
    channels: Sequence[ChannelData]
    name: str | None = None


_TARGET_ATTRIBUTES = {"POSITION": 3, "NORMAL": 3, "TANGENT": 3}
_EXTRA_ATTRIBUTE = re.compile(r"^(TEXCOORD|COLOR)_(0|[1-9][0-9]{0,2})$|^TANGENT$")
_INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")
_PATH_WIDTH = {"translation": 3, "rotation": 4, "scale": 3}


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
    for name in sorted(prim.attributes):
        m = _EXTRA_ATTRIBUTE.match(name)
        if m is None or name == "TEXCOORD_0" or name in attrs:
            raise ValueError(f"{path}.attributes: {name!r} is not TEXCOORD_<n> (n >= 1), COLOR_<n> or TANGENT")
        arr = np.asarray(prim.attributes[name])
        if name == "TANGENT":
            width = 4
        elif m.group(1) == "COLOR":
            width = arr.shape[1] if arr.ndim == 2 and arr.shape[1] in (3, 4) else 4
        else:
            width = 2
        attrs[name] = b.accessor(_floats(arr, width, n, f"{path}.attributes.{name}"), f"VEC{width}", 5126)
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
    nodes: Sequence[NodeData] | None = None,
    skins: Sequence[SkinData] = (),
    animations: Sequence[AnimationData] = (),
    scene_nodes: Sequence[int] | None = None,
    textures: Sequence[Mapping[str, Any]] | None = None,
    samplers: Sequence[Mapping[str, Any]] = (),
    extensions_used: Sequence[str] = (),
    extensions: Mapping[str, Any] | None = None,
) -> bytes:
    """Write meshes as a GLB: each on its own root node of scene 0, or placed by `nodes`.

    Args:
        materials: raw glTF material objects, written as given; they may reference textures
            by index (texture `i` shows image `i` unless `textures` says otherwise).
        extras: JSON-serialisable root `extras` (no NaN).
        nodes: the scene's node tree; without it every mesh gets one root node. Skins and
            animations need it, since they address nodes.
        scene_nodes: roots of scene 0 (default: every node that is nobody's child).
        textures: raw glTF texture objects (`{"source": image, "sampler": s}`), for materials
            whose textures share images or use samplers; default one texture per image.
        samplers: raw glTF sampler objects the textures reference.
        extensions_used: extension names the materials use (glTF requires them declared).
        extensions: root `extensions` objects, written as given (JSON-serialisable).

    Raises:
        ValueError: shapes, index ranges, non-finite values, inconsistent morph targets, a node
            graph that is not a tree, animation samplers that do not fit their channel.
    """
    b = _Builder()
    doc: dict[str, Any] = {"asset": {"version": "2.0", "generator": GENERATOR}}
    if extensions_used:
        doc["extensionsUsed"] = sorted({str(e) for e in extensions_used})
    mesh_json: list[dict[str, Any]] = []
    target_counts: list[int] = []
    for m, mesh in enumerate(meshes):
        if not mesh.primitives:
            raise ValueError(f"meshes[{m}] has no primitives")
        prims = [_write_primitive(b, p, f"meshes[{m}].primitives[{i}]", len(materials))
                 for i, p in enumerate(mesh.primitives)]
        n_targets = {len(p.get("targets", [])) for p in prims}
        if len(n_targets) != 1:
            raise ValueError(f"meshes[{m}]: every primitive needs the same number of targets")
        (count,) = n_targets
        target_counts.append(count)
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
    if nodes is not None:
        node_json, roots = _write_nodes(nodes, scene_nodes, target_counts, len(skins))
        doc["scene"] = 0
        doc["scenes"] = [{"nodes": roots}]
        doc["nodes"] = node_json
        if mesh_json:
            doc["meshes"] = mesh_json
        if skins:
            doc["skins"] = _write_skins(b, skins, nodes)
        if animations:
            doc["animations"] = _write_animations(b, animations, nodes, target_counts)
    elif skins or animations or scene_nodes is not None:
        raise ValueError("skins, animations and scene_nodes need `nodes`")
    elif mesh_json:
        default_nodes: list[dict[str, Any]] = []
        for m, mesh in enumerate(meshes):
            node: dict[str, Any] = {"mesh": m}
            if mesh.name is not None:
                node["name"] = mesh.name
            default_nodes.append(node)
        doc["scene"] = 0
        doc["scenes"] = [{"nodes": list(range(len(default_nodes)))}]
        doc["nodes"] = default_nodes
        doc["meshes"] = mesh_json
    if materials:
        doc["materials"] = [dict(mat) for mat in materials]
    if samplers:
        doc["samplers"] = [dict(smp) for smp in samplers]
    if images or textures:
        image_json: list[dict[str, Any]] = []
        for image in images:
            img: dict[str, Any] = {"bufferView": b.view(bytes(image.data), None),
                                   "mimeType": image.mime_type}
            if image.name is not None:
                img["name"] = image.name
            image_json.append(img)
        if textures is None:
            doc["textures"] = [{"source": i} for i in range(len(images))]
        else:
            for t, tex in enumerate(textures):
                src, smp = tex.get("source"), tex.get("sampler")
                if not isinstance(src, int) or not 0 <= src < len(images):
                    raise ValueError(f"textures[{t}].source {src!r} but {len(images)} images")
                if smp is not None and (not isinstance(smp, int) or not 0 <= smp < len(samplers)):
                    raise ValueError(f"textures[{t}].sampler {smp!r} but {len(samplers)} samplers")
            doc["textures"] = [dict(tex) for tex in textures]
        if image_json:
            doc["images"] = image_json
    if b.accessors:
        doc["accessors"] = b.accessors
    if b.views:
        doc["bufferViews"] = b.views
        doc["buffers"] = [{"byteLength": len(b.bin)}]
    if extensions:
        doc["extensions"] = dict(extensions)
    if extras:
        doc["extras"] = dict(extras)
    return assemble_glb(doc, bytes(b.bin) if b.views else None)


def _vec(value: npt.ArrayLike, n: int, what: str) -> list[float]:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (n,) or not np.isfinite(arr).all():
        raise ValueError(f"{what} must be {n} finite numbers")
    return [float(v) for v in arr]


def _write_nodes(nodes: Sequence[NodeData], scene_nodes: Sequence[int] | None,
                 target_counts: Sequence[int], n_skins: int) -> tuple[list[dict[str, Any]], list[int]]:
    """Node JSON and scene roots; the graph must be a forest (each child has one parent)."""
    n = len(nodes)
    parent = [-1] * n
    out: list[dict[str, Any]] = []
    for i, node in enumerate(nodes):
        path = f"nodes[{i}]"
        entry: dict[str, Any] = {}
        if node.name is not None:
            entry["name"] = node.name
        children = [int(c) for c in node.children]
        for c in children:
            if not 0 <= c < n or c == i:
                raise ValueError(f"{path}.children: {c} is not another node (0..{n - 1})")
            if parent[c] != -1:
                raise ValueError(f"{path}.children: node {c} already has parent {parent[c]}")
            parent[c] = i
        if children:
            entry["children"] = children
        if node.matrix is not None:
            if any(v is not None for v in (node.translation, node.rotation, node.scale)):
                raise ValueError(f"{path}: give TRS or a matrix, not both")
            m = np.asarray(node.matrix, dtype=np.float64).reshape(4, 4)
            if not np.isfinite(m).all() or not np.allclose(m[3], [0, 0, 0, 1], atol=1e-9):
                raise ValueError(f"{path}.matrix must be finite and affine (last row 0, 0, 0, 1)")
            entry["matrix"] = [float(v) for v in m.T.reshape(-1)]
        if node.translation is not None:
            entry["translation"] = _vec(node.translation, 3, f"{path}.translation")
        if node.rotation is not None:
            q = _vec(node.rotation, 4, f"{path}.rotation")
            if abs(float(np.linalg.norm(q)) - 1.0) > 1e-6:
                raise ValueError(f"{path}.rotation must be a unit quaternion")
            entry["rotation"] = q
        if node.scale is not None:
            entry["scale"] = _vec(node.scale, 3, f"{path}.scale")
        if node.mesh is not None:
            if not 0 <= node.mesh < len(target_counts):
                raise ValueError(f"{path}.mesh {node.mesh} but {len(target_counts)} meshes")
            entry["mesh"] = node.mesh
        if node.skin is not None:
            if not 0 <= node.skin < n_skins or node.mesh is None:
                raise ValueError(f"{path}.skin {node.skin}: needs a mesh and one of {n_skins} skins")
            entry["skin"] = node.skin
        if node.weights is not None:
            count = target_counts[node.mesh] if node.mesh is not None else -1
            if len(node.weights) != count:
                raise ValueError(f"{path}.weights needs one value per morph target of its mesh")
            entry["weights"] = _vec(node.weights, count, f"{path}.weights")
        if node.extensions:
            entry["extensions"] = dict(node.extensions)
        if node.extras:
            entry["extras"] = dict(node.extras)
        out.append(entry)
    # With one parent each, a node that no root reaches lies on a cycle.
    reached = [False] * n
    stack = [i for i in range(n) if parent[i] == -1]
    while stack:
        i = stack.pop()
        reached[i] = True
        stack.extend(nodes[i].children)
    if not all(reached):
        raise ValueError(f"nodes[{reached.index(False)}] is on a cycle")
    if scene_nodes is None:
        roots = [i for i in range(n) if parent[i] == -1]
    else:
        roots = [int(r) for r in scene_nodes]
        bad = [r for r in roots if not 0 <= r < n or parent[r] != -1]
        if bad or len(set(roots)) != len(roots):
            raise ValueError(f"scene_nodes must be distinct root nodes; {bad or roots} are not")
    return out, roots


def _write_skins(b: _Builder, skins: Sequence[SkinData], nodes: Sequence[NodeData]) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    for s, skin in enumerate(skins):
        path = f"skins[{s}]"
        joints = [int(j) for j in skin.joints]
        if not joints or len(set(joints)) != len(joints) or not all(0 <= j < len(nodes) for j in joints):
            raise ValueError(f"{path}.joints must be distinct node indices (at least one)")
        entry: dict[str, Any] = {"joints": joints}
        if skin.inverse_bind_matrices is not None:
            ibm = np.asarray(skin.inverse_bind_matrices, dtype=np.float64)
            if ibm.size != 16 * len(joints):
                raise ValueError(f"{path}.inverse_bind_matrices must be [{len(joints)}, 4, 4]")
            ibm = ibm.reshape(len(joints), 4, 4)
            if not np.isfinite(ibm).all() or not np.allclose(ibm[:, 3], [0, 0, 0, 1], atol=1e-6):
                raise ValueError(f"{path}.inverse_bind_matrices must be finite and affine")
            col = np.ascontiguousarray(ibm.transpose(0, 2, 1), dtype="<f4")
            col[:, :, 3] = (0, 0, 0, 1)  # exact bottom row: the validator compares it exactly
            entry["inverseBindMatrices"] = b.accessor(col.reshape(len(joints), 16), "MAT4", 5126,
                                                      target=None)
        if skin.skeleton is not None:
            if not 0 <= skin.skeleton < len(nodes):
                raise ValueError(f"{path}.skeleton {skin.skeleton} is not a node")
            entry["skeleton"] = int(skin.skeleton)
        if skin.name is not None:
            entry["name"] = skin.name
        out.append(entry)
    return out


def _write_animations(b: _Builder, animations: Sequence[AnimationData], nodes: Sequence[NodeData],
                      target_counts: Sequence[int]) -> list[dict[str, Any]]:
    """Samplers and channels; identical key-time arrays share one input accessor."""
    inputs: dict[bytes, int] = {}
    out: list[dict[str, Any]] = []
    for a, anim in enumerate(animations):
        path = f"animations[{a}]"
        if not anim.channels:
            raise ValueError(f"{path} has no channels")
        widths: dict[int, tuple[str, int]] = {}
        channels: list[dict[str, Any]] = []
        seen: set[tuple[int, str]] = set()
        for c, ch in enumerate(anim.channels):
            cpath = f"{path}.channels[{c}]"
            if not 0 <= ch.sampler < len(anim.samplers):
                raise ValueError(f"{cpath}.sampler {ch.sampler} but {len(anim.samplers)} samplers")
            if not 0 <= ch.node < len(nodes):
                raise ValueError(f"{cpath}.node {ch.node} is not a node")
            if (ch.node, ch.path) in seen:
                raise ValueError(f"{cpath}: node {ch.node} {ch.path} is animated twice")
            seen.add((ch.node, ch.path))
            if ch.path == "weights":
                mesh = nodes[ch.node].mesh
                width = target_counts[mesh] if mesh is not None else 0
                if width == 0:
                    raise ValueError(f"{cpath}: weights of a node without morph targets")
            elif ch.path in _PATH_WIDTH:
                if nodes[ch.node].matrix is not None:
                    raise ValueError(f"{cpath}: node {ch.node} has a matrix; glTF animates TRS only")
                width = _PATH_WIDTH[ch.path]
            else:
                raise ValueError(f"{cpath}.path {ch.path!r} is not translation/rotation/scale/weights")
            if widths.setdefault(ch.sampler, (ch.path, width)) != (ch.path, width):
                raise ValueError(f"{cpath}: sampler {ch.sampler} already feeds a different target")
            channels.append({"sampler": ch.sampler, "target": {"node": ch.node, "path": ch.path}})
        samplers: list[dict[str, Any]] = []
        for si, smp in enumerate(anim.samplers):
            spath = f"{path}.samplers[{si}]"
            if si not in widths:
                raise ValueError(f"{spath} feeds no channel")
            tpath, width = widths[si]
            if smp.interpolation not in _INTERPOLATIONS:
                raise ValueError(f"{spath}.interpolation {smp.interpolation!r}")
            times = np.ascontiguousarray(np.asarray(smp.input, dtype=np.float64), dtype="<f4")
            if times.ndim != 1 or times.size == 0 or not np.isfinite(times).all():
                raise ValueError(f"{spath}.input must be a non-empty 1-D array of finite times")
            if float(times[0]) < 0 or (times.size > 1 and not bool(np.all(np.diff(times) > 0))):
                raise ValueError(f"{spath}.input must be >= 0 and strictly increasing as float32")
            per_key = 3 if smp.interpolation == "CUBICSPLINE" else 1
            values = np.asarray(smp.output, dtype=np.float64).reshape(-1)
            if values.size != times.size * per_key * width:
                raise ValueError(f"{spath}.output has {values.size} numbers; {times.size} keys of "
                                 f"{tpath} need {times.size * per_key * width}")
            rows = _floats(values.reshape(-1, width), width, None, f"{spath}.output")
            if tpath == "rotation" and smp.interpolation != "CUBICSPLINE" and not np.allclose(
                    np.linalg.norm(rows.astype(np.float64), axis=1), 1.0, atol=1e-6):
                raise ValueError(f"{spath}.output: rotations must be unit quaternions")
            key = times.tobytes()
            if key not in inputs:
                inputs[key] = b.accessor(times.reshape(-1, 1), "SCALAR", 5126, target=None,
                                         bounds=True)
            out_type = "SCALAR" if tpath == "weights" else f"VEC{width}"
            data = rows.reshape(-1, 1) if tpath == "weights" else rows
            entry: dict[str, Any] = {"input": inputs[key],
                                     "output": b.accessor(data, out_type, 5126, target=None)}
            if smp.interpolation != "LINEAR":
                entry["interpolation"] = smp.interpolation
            samplers.append(entry)
        anim_json: dict[str, Any] = {"channels": channels, "samplers": samplers}
        if anim.name is not None:
            anim_json["name"] = anim.name
        out.append(anim_json)
    return out


def assemble_glb(doc: dict[str, Any], bin_data: bytes | None) -> bytes:
    """A GLB of a glTF JSON document and its BIN chunk (each padded to 4 bytes)."""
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
