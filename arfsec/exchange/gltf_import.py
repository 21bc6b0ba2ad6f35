"""glTF 2.0 / GLB / VRM -> ARF package (`arf import`).

What becomes what (docs/exchange.md has the full table and the reasons):

- every glTF node -> an ARF node with the same index as id, TRS or matrix (column-major in
  glTF, transposed to ARF's row-major); VRM humanoid bones get a 23090-14 `mapping` path;
- each skin used by a mesh of the scene -> a Skeleton: `skin.joints` in order, then any
  *animated* non-joint ancestor of a joint (so its animation reaches the joints below; it gets
  zero weight), the inverse bind matrices as one row-major `[J, 16]` float32 tensor (identities
  when the skin has none, as glTF says);
- each mesh instance of the scene (node with a mesh) -> one GLB with its triangle primitives
  kept (strips and fans become lists, points and lines are dropped), normals, UVs, materials and
  their images. A skinned mesh keeps its vertices (glTF puts them in bind space and ignores the
  node's transform); an unskinned one has its node's world transform baked in, since ARF meshes
  hang off no node;
- the skin weights -> one dense `[V, J]` float32 tensor over the GLB's vertices, summing every
  JOINTS_n/WEIGHTS_n set, rows renormalised;
- morph targets -> a BlendshapeSet of absolute-position GLBs (base + displacement), named from
  `mesh.extras.targetNames`, else the VRM expression that alone drives the target, else
  `target_<k>`; VRM expressions and ARKit-named shapes -> `components.mappings`;
- VRM meta -> `metadata` (name, authors, ...) and `metadata.license`;
- glTF animations -> stored AAU tracks (`arfsec.exchange.animation`), one per animation, added
  with `arfsec.tracks.add_track`.

Input is outside input: the reader (`arfsec.codec.gltf`) checks every offset, count and the
node tree before anything is decoded; this module adds the checks that need the skin (joint
indices below the joint count, finite non-negative weights, finite affine inverse bind
matrices), and sizes every allocation (`[V, J]` weights, animation frames) against `Limits`
first. Everything is derived from the input bytes alone, so the same file gives the same package
bytes (the avatar id is a UUID of the input's SHA-256).
"""

from __future__ import annotations

import hashlib
import os
import re
import urllib.parse
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from pydantic import ValidationError

from arfsec.animate.frameworks import ARKIT_BLENDSHAPES, ARKIT_URN
from arfsec.animate.transforms import compose_trs, hierarchy_order
from arfsec.codec._gltf_validate import texcoord_mismatches
from arfsec.codec.glb_writer import MeshData, PrimitiveData, write_glb
from arfsec.codec.gltf import GltfAsset, Primitive, load_gltf
from arfsec.codec.tensor import encode_tensor
from arfsec.errors import GltfError, LimitExceeded, UsageError
from arfsec.exchange._attributes import extra_attributes, unit_vectors
from arfsec.exchange._materials import MaterialCopier
from arfsec.exchange.animation import (
    BLENDSHAPE_URN,
    BODY_URN,
    AnimationBindings,
    JointTarget,
    MorphTarget,
    Track,
    decompose,
    gltf_animations_to_tracks,
)
from arfsec.exchange.vrm import VRM_EXPRESSIONS_URN, VrmInfo, arkit_correspondences, read_vrm
from arfsec.exchange.vrm_keep import MEMBER, keep_vrm_extensions
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.model import (
    Asset,
    BlendshapeSet,
    Components,
    DataItem,
    DataType,
    Document,
    License,
    Lod,
    MappingEntry,
    Mesh,
    Metadata,
    Node,
    Preamble,
    Skeleton,
    Skin,
    Structure,
    SupportedAnimations,
)
from arfsec.model import Mapping as MappingModel
from arfsec.package import build_package
from arfsec.sample.skeleton import HUMANOID

__all__ = ["ID_NAMESPACE", "ImportOptions", "ImportResult", "import_file", "import_gltf"]

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
Warn = Callable[[str], None]

#: Namespace of the UUIDv5 avatar ids derived from the input's SHA-256.
ID_NAMESPACE = uuid.UUID("6f0c1a52-3d7e-5b8a-9c41-2e6a1f0b7d93")
#: LOD name every imported asset gets (IDCC's default selection, blender2arf's name).
LOD_NAME = "high_quality"
_HUMANOID_PATHS = {j.name: j.path for j in HUMANOID}
_SAFE = re.compile(r"[^A-Za-z0-9_-]+")
_DEVICE_NAMES = {"con", "prn", "aux", "nul", *(f"com{i}" for i in range(10)), *(f"lpt{i}" for i in range(10))}


@dataclass(frozen=True)
class ImportOptions:
    """Choices the input does not make. `age` -1 means unknown (a strict-mode warning)."""

    name: str | None = None
    age: int | float = -1
    gender: str = "unspecified"
    #: Sample animations at this many frames per second *and* at every key time (default 30
    #: Hz, so a sparse curve is not reduced to its keys); None samples at the key times only.
    rate: float | None = 30.0
    limits: Limits = DEFAULT_LIMITS


@dataclass
class ImportResult:
    """The package to write: document, data items' bytes and stored tracks."""

    document: Document
    items: dict[str, bytes]
    tracks: list[Track]
    warnings: list[str]
    source_format: str
    sha256: str
    counts: dict[str, int] = field(default_factory=dict)

    def write(self, path: str | os.PathLike[str], *, limits: Limits = DEFAULT_LIMITS) -> None:
        """Write the package atomically, then add each track through `arfsec.tracks`, which
        checks the stream against the package before storing it."""
        from arfsec.tracks import add_track

        out = Path(path)
        # Built beside the target and renamed at the end: a failure leaves no half-made package.
        tmp = out.with_name(f".{out.name}.importing")
        try:
            build_package(tmp, self.document, self.items)
            for t in self.tracks:
                add_track(tmp, t.name, t.data, sequences=[(t.name, t.start, t.end)], mode="strict",
                          limits=limits)
            tmp.replace(out)
        finally:
            tmp.unlink(missing_ok=True)

    def summary(self) -> dict[str, Any]:
        md = self.document.metadata
        return {
            "format": self.source_format,
            "sha256": self.sha256,
            "name": md.name,
            "id": md.id,
            "license": md.license.model_dump(mode="json", exclude_none=True) if md.license else None,
            "counts": dict(self.counts),
            "tracks": [{"name": t.name, "profile": t.profile, "timescale": t.timescale, "frames": t.frames,
                        "start": t.start, "end": t.end, "joints": t.joints, "shapes": t.shapes,
                        "rate": t.rate, "keys": t.keys, "between": dict(t.between)}
                       for t in self.tracks],
            "warnings": list(self.warnings),
        }


# --- helpers -----------------------------------------------------------------------------------


class _Names:
    """Entry-safe, unique (case-insensitively: zip names collide on macOS and Windows) stems."""

    def __init__(self) -> None:
        self.used: set[str] = set()

    def stem(self, name: str, fallback: str) -> str:
        base = _SAFE.sub("_", name).strip("_-")[:48] or fallback
        if base.lower() in _DEVICE_NAMES:  # CON, NUL, COM1, ...: not a file name on Windows
            base = f"_{base}"
        stem, k = base, 2
        while stem.lower() in self.used:
            stem = f"{base}_{k}"
            k += 1
        self.used.add(stem.lower())
        return stem


class _Items:
    """Data items with sequential ids and their bytes, each at a unique uri."""

    def __init__(self) -> None:
        self.items: list[DataItem] = []
        self.payload: dict[str, bytes] = {}
        self.names: dict[str, _Names] = {}

    def add(self, name: str, type_: str, folder: str, stem: str, ext: str, data: bytes) -> int:
        safe = self.names.setdefault(folder, _Names()).stem(stem, "item")
        uri = f"{folder}/{safe}{ext}"
        item_id = len(self.items)
        self.items.append(DataItem(id=item_id, name=name, type=type_, uri=uri))
        self.payload[uri] = data
        return item_id


def _unique_names(names: list[str]) -> list[str]:
    seen: set[str] = set()
    out = []
    for n in names:
        cand, k = n, 2
        while cand in seen:
            cand = f"{n}_{k}"
            k += 1
        seen.add(cand)
        out.append(cand)
    return out


def _triangles(prim: Primitive) -> npt.NDArray[np.uint32] | None:
    """[T, 3] triangle list of a triangles/strip/fan primitive (glTF 2.0 section 3.7.2.1)."""
    n = prim.vertex_count
    idx = prim.indices if prim.indices is not None else np.arange(n, dtype=np.uint32)
    if prim.mode == 4:
        return idx.reshape(-1, 3)
    if len(idx) < 3:
        return np.zeros((0, 3), dtype=np.uint32)
    i = np.arange(len(idx) - 2)
    if prim.mode == 5:  # strip: every other triangle swaps its last two vertices
        odd = i % 2
        return np.stack([idx[i], idx[i + 1 + odd], idx[i + 2 - odd]], axis=1)
    if prim.mode == 6:  # fan
        return np.stack([idx[i + 1], idx[i + 2], np.full_like(idx[i], idx[0])], axis=1)
    return None


def _inverse(m: F64) -> F64:
    """Inverse of (a batch of) matrices; the pseudo-inverse for a singular one (a zero scale
    hides a glTF node: it is legal, and must not crash the import)."""
    try:
        if np.all(np.abs(np.linalg.det(m)) > 1e-300):
            return np.asarray(np.linalg.inv(m), dtype=np.float64)
    except np.linalg.LinAlgError:
        pass
    return np.asarray(np.linalg.pinv(m), dtype=np.float64)


def _finite(arr: npt.NDArray[np.floating], path: str) -> None:
    """Vertex data must be finite (after baking too: a huge scale can overflow float32)."""
    if not np.isfinite(arr).all():
        bad = int(np.argmax(~np.isfinite(arr).reshape(len(arr), -1).all(axis=1)))
        raise GltfError(f"{path}: element {bad} is NaN or infinite", path=path)


def _normalise(v: F64) -> F64:
    n = np.linalg.norm(v, axis=1, keepdims=True)
    out: F64 = v / np.where(n == 0, 1.0, n)
    return out


# --- the importer ------------------------------------------------------------------------------


@dataclass
class _Part:
    """One kept primitive, in avatar space (unskinned) or bind space (skinned)."""

    positions: F32
    normals: F32 | None
    uvs: F32 | None
    triangles: npt.NDArray[np.uint32]
    material: int | None
    source: Primitive
    targets: list[tuple[F32, F32 | None]]  # (position delta, normal delta) per morph target
    attributes: dict[str, F32] = field(default_factory=dict)  # TEXCOORD_n, COLOR_n, TANGENT


class _Importer:
    def __init__(self, data: bytes, filename: str | None, options: ImportOptions,
                 resolve: Callable[[str], bytes] | None) -> None:
        self.data = data
        self.filename = filename
        self.options = options
        self.limits = options.limits
        self.warnings: list[str] = []
        self.asset: GltfAsset = load_gltf(data, resolve_uri=resolve, limits=self.limits, where=filename,
                                          warn=self.warn)
        self.resolve = resolve
        self.doc: dict[str, Any] = self.asset.json
        self.nodes: list[dict[str, Any]] = self.doc.get("nodes") or []
        n = len(self.nodes)
        self.parent = [-1] * n
        for i, node in enumerate(self.nodes):
            for c in node.get("children") or []:
                self.parent[c] = i
        self.vrm: VrmInfo | None = read_vrm(self.doc, self.warn)
        for e in self.vrm.expressions if self.vrm else []:
            if e.other_binds:
                self.warn(f"VRM expression {e.name!r}: {e.other_binds} material colour / texture transform "
                          "bind(s) have no ARF counterpart; only morph target binds are converted")
        self.items = _Items()
        self.mesh_names = _Names()
        self.used_mesh_names: set[str] = set()
        self.animated = self._animated_nodes()
        self.kept = keep_vrm_extensions(self.doc, self.vrm.version if self.vrm else None, self.warn)
        self.mesh_sources: list[dict[str, int]] = []
        for path, message in texcoord_mismatches(self.doc):
            self.warn(f"{path}: {message} (kept as written; the Khronos validator refuses it)")

    def warn(self, message: str) -> None:
        self.warnings.append(message)

    # -- nodes ---------------------------------------------------------------------------------

    def _animated_nodes(self) -> set[int]:
        out: set[int] = set()
        for anim in self.doc.get("animations") or []:
            for ch in anim.get("channels") or []:
                t = ch.get("target") or {}
                if t.get("path") in ("translation", "rotation", "scale") and isinstance(t.get("node"), int):
                    out.add(t["node"])
        return out

    def _rotation(self, i: int) -> list[float] | None:
        r = self.nodes[i].get("rotation")
        if r is None:
            return None
        q = np.asarray(r, dtype=np.float64)
        norm = float(np.linalg.norm(q))
        if norm < 1e-8:
            raise GltfError(f"nodes[{i}].rotation is a zero quaternion", path=f"nodes[{i}].rotation")
        if abs(norm - 1.0) > 1e-6:
            self.warn(f"nodes[{i}].rotation has length {norm:.6g}; normalised")
            q = q / norm
        return [float(v) for v in q]

    def _matrix(self, i: int) -> F64 | None:
        m = self.nodes[i].get("matrix")
        if m is None:
            return None
        rm = np.asarray(m, dtype=np.float64).reshape(4, 4).T  # glTF is column-major
        if not np.allclose(rm[3], [0, 0, 0, 1], atol=1e-9) or not np.isfinite(rm).all():
            raise GltfError(f"nodes[{i}].matrix is not an affine transform", path=f"nodes[{i}].matrix")
        return rm

    def local_matrices(self) -> F64:
        n = len(self.nodes)
        out = np.empty((n, 4, 4))
        self.rotations = [self._rotation(i) for i in range(n)]
        for i, node in enumerate(self.nodes):
            m = self._matrix(i)
            out[i] = m if m is not None else compose_trs(node.get("translation"), self.rotations[i],
                                                         node.get("scale"))
        return out

    def arf_nodes(self) -> list[Node]:
        bones = {node: bone for bone, node in (self.vrm.humanoid.items() if self.vrm else [])}
        out = []
        for i, node in enumerate(self.nodes):
            obj: dict[str, Any] = {"id": i, "name": node["name"] if isinstance(node.get("name"), str) else f"node{i}"}
            if i in bones and bones[i] in _HUMANOID_PATHS:
                obj["mapping"] = _HUMANOID_PATHS[bones[i]]
            if self.parent[i] >= 0:
                obj["parent"] = self.parent[i]
            obj["children"] = list(node.get("children") or [])
            m = self._matrix(i)
            if m is not None:
                obj["transform"] = [float(v) for v in m.reshape(-1)]
            else:
                if "translation" in node:
                    obj["translation"] = [float(v) for v in node["translation"]]
                if self.rotations[i] is not None:
                    obj["rotation"] = self.rotations[i]
                if "scale" in node:
                    obj["scale"] = [float(v) for v in node["scale"]]
            out.append(Node.model_validate(obj))
        return out

    def scene_instances(self) -> list[tuple[int, int]]:
        """(node, mesh) of every mesh node the scene shows, depth first in children order."""
        scenes = self.doc.get("scenes") or []
        scene = self.doc.get("scene", 0 if scenes else None)
        if scene is None:
            roots = [i for i in range(len(self.nodes)) if self.parent[i] < 0]
        else:
            roots = list(scenes[scene].get("nodes") or [])
        out: list[tuple[int, int]] = []
        reached: set[int] = set()
        stack = list(reversed(roots))
        while stack:
            i = stack.pop()
            reached.add(i)
            if "mesh" in self.nodes[i]:
                out.append((i, self.nodes[i]["mesh"]))
            stack.extend(reversed(self.nodes[i].get("children") or []))
        skipped = [i for i, nd in enumerate(self.nodes) if "mesh" in nd and i not in reached]
        if skipped:
            self.warn(f"{len(skipped)} mesh node(s) outside the scene (e.g. nodes[{skipped[0]}]) are not imported")
        return out

    # -- skins ---------------------------------------------------------------------------------

    def skeleton(self, s: int) -> tuple[Skeleton, list[int]]:
        """The ARF skeleton of skin `s` and its joint nodes (skin joints, then animated
        non-joint ancestors)."""
        if s in self.skeletons:
            return self.skeletons[s]
        skin = self.doc["skins"][s]
        joints: list[int] = list(skin["joints"])
        joint_set = set(joints)
        extra: set[int] = set()
        for j in joints:
            p = self.parent[j]
            while p >= 0:
                if p not in joint_set and p in self.animated:
                    extra.add(p)
                p = self.parent[p]
        nodes = joints + sorted(extra)
        J = len(joints)
        if "inverseBindMatrices" in skin:
            ibm = self.asset.matrices(skin["inverseBindMatrices"])[:J].astype(np.float64)
            if not np.isfinite(ibm).all():
                raise GltfError(f"skins[{s}].inverseBindMatrices hold NaN or infinite values",
                                path=f"skins[{s}].inverseBindMatrices")
            if not np.allclose(ibm[:, 3], [0, 0, 0, 1], atol=1e-5):
                raise GltfError(f"skins[{s}].inverseBindMatrices are not affine (fourth row must be 0, 0, 0, 1)",
                                path=f"skins[{s}].inverseBindMatrices")
            ibm[:, 3] = (0, 0, 0, 1)
        else:
            ibm = np.repeat(np.eye(4)[None], J, axis=0)
        if extra:
            # Zero-weight joints: any invertible bind works; the rest pose keeps them neutral.
            ibm = np.concatenate([ibm, _inverse(self.globals[sorted(extra)])])
            self.warn(f"skins[{s}]: animated non-joint ancestor node(s) {sorted(extra)} became joints of "
                      "the skeleton (zero weight) so their animation moves the joints below")
        name = skin.get("name") if isinstance(skin.get("name"), str) else f"skin{s}"
        ibm_id = self.items.add(f"{name}_ibm", DataType.DENSE, "data", f"{name}_ibm", ".bin",
                                encode_tensor(ibm.reshape(len(nodes), 16).astype(np.float32)))
        root = self._skeleton_root(skin, nodes)
        sk = Skeleton(id=s, name=name, root=root, joints=nodes, inverseBindMatrix=ibm_id)
        self.skeletons[s] = (sk, nodes)
        return self.skeletons[s]

    def _skeleton_root(self, skin: dict[str, Any], joints: list[int]) -> int:
        if isinstance(skin.get("skeleton"), int):
            return int(skin["skeleton"])
        chains = []
        for j in joints:
            chain = [j]
            while self.parent[chain[-1]] >= 0:
                chain.append(self.parent[chain[-1]])
            chains.append(chain[::-1])
        common = chains[0]
        for c in chains[1:]:
            k = 0
            while k < min(len(common), len(c)) and common[k] == c[k]:
                k += 1
            common = common[:k]
        # The closest common ancestor; joints in separate trees have none: the first joint's root.
        return common[-1] if common else chains[0][0]

    def _weights(self, parts: list[_Part], skin: int, joint_count: int, where: str) -> F32:
        J_skin = len(self.doc["skins"][skin]["joints"])
        V = sum(p.positions.shape[0] for p in parts)
        if V * joint_count > self.limits.max_tensor_elements:
            raise LimitExceeded("max_tensor_elements", V * joint_count, self.limits.max_tensor_elements,
                                f"{where} skin weights [{V}, {joint_count}]")
        dense = np.zeros((V, joint_count), dtype=np.float32)
        row = 0
        for p in parts:
            prim, n = p.source, p.positions.shape[0]
            if not prim.joints:
                raise GltfError(f"{where}: a primitive of a skinned mesh has no JOINTS_0/WEIGHTS_0", path=where)
            rows = np.repeat(np.arange(row, row + n), 4)
            for k, (j, w) in enumerate(zip(prim.joints, prim.weights, strict=True)):
                if int(j.max()) >= J_skin:
                    bad = int(np.argmax(j.max(axis=1) >= J_skin))
                    raise GltfError(f"{where}: JOINTS_{k} of vertex {bad} names joint {int(j[bad].max())}, but "
                                    f"skins[{skin}] has {J_skin} joints", path=f"{where}.attributes.JOINTS_{k}")
                if not np.isfinite(w).all() or (w < 0).any():
                    bad = int(np.argmax(~np.isfinite(w).all(axis=1) | (w < 0).any(axis=1)))
                    raise GltfError(f"{where}: WEIGHTS_{k} of vertex {bad} is {w[bad].tolist()}: weights must be "
                                    "finite and non-negative", path=f"{where}.attributes.WEIGHTS_{k}")
                np.add.at(dense, (rows, j.reshape(-1).astype(np.intp)), w.reshape(-1))
            row += n
        total = dense.sum(axis=1, keepdims=True)
        empty = int(np.count_nonzero(total == 0))
        if empty:
            self.warn(f"{where}: {empty} vertices have no skin weight; they stay at the skeleton origin")
        dense /= np.where(total == 0, 1.0, total)
        return dense

    # -- meshes --------------------------------------------------------------------------------

    def parts(self, node: int, mesh: int, skinned: bool, copier: MaterialCopier) -> list[_Part]:
        """The mesh's triangle primitives; an unskinned one moved to where its node puts it."""
        # Baking may overflow float32 (a huge scale): the values become inf and are refused.
        with np.errstate(over="ignore", invalid="ignore"):
            return self._parts(node, mesh, skinned, copier)

    def _parts(self, node: int, mesh: int, skinned: bool, copier: MaterialCopier) -> list[_Part]:
        prims = self.asset.mesh_primitives(mesh)
        g = self.globals[node]
        bake = not skinned and not np.array_equal(g, np.eye(4))
        lin = g[:3, :3]
        normal_m = _inverse(lin).T if bake else None
        flip = bake and float(np.linalg.det(lin)) < 0
        out = []
        for p, prim in enumerate(prims):
            tris = _triangles(prim)
            if tris is None:
                self.warn(f"meshes[{mesh}].primitives[{p}]: mode {prim.mode} (points/lines) is not a surface; dropped")
                continue
            if not len(tris):
                self.warn(f"meshes[{mesh}].primitives[{p}] has no triangles; dropped")
                continue
            where = f"meshes[{mesh}].primitives[{p}]"
            pos = prim.positions.astype(np.float64)
            nrm = None
            if prim.normals is not None:
                _finite(prim.normals, f"{where}.attributes.NORMAL")
                nrm = unit_vectors(prim.normals, f"{where}.attributes.NORMAL", self.warn).astype(np.float64)
            extra = extra_attributes(self.asset, prim, where, self.warn)
            if "TANGENT" in extra:
                tan = extra["TANGENT"]
                tan[:, :3] = unit_vectors(tan[:, :3], f"{where}.attributes.TANGENT", self.warn)
            targets: list[tuple[F32, F32 | None]] = []
            dropped = sorted({name for t in prim.targets for name in t if name not in ("POSITION", "NORMAL")})
            if dropped:
                self.warn(f"{where}.targets: {', '.join(dropped)} displacements are not carried (ARF blendshapes are "
                          "positions and normals); dropped")
            for t in prim.targets:
                dp = t.get("POSITION")
                dn = t.get("NORMAL")
                dp64 = np.zeros_like(pos) if dp is None else dp.astype(np.float64)
                dn64 = None if dn is None else dn.astype(np.float64)
                if bake:
                    dp64 = dp64 @ lin.T
                    dn64 = None if dn64 is None else dn64 @ normal_m.T  # type: ignore[union-attr]
                targets.append((dp64.astype(np.float32), None if dn64 is None else dn64.astype(np.float32)))
            if bake:
                pos = pos @ lin.T + g[:3, 3]
                if nrm is not None:
                    nrm = _normalise(nrm @ normal_m.T)  # type: ignore[union-attr]
                if "TANGENT" in extra:  # tangents follow the surface (lin); a mirror flips the bitangent
                    tan = extra["TANGENT"]
                    tan[:, :3] = _normalise(tan[:, :3].astype(np.float64) @ lin.T)
                    if flip:
                        tan[:, 3] = -tan[:, 3]
                if flip:  # a mirroring transform turns the faces inside out; glTF flips the winding
                    tris = tris[:, [0, 2, 1]]
            pos32 = pos.astype(np.float32)
            _finite(pos32, f"{where}.attributes.POSITION")
            for arr, attr in ((nrm, "NORMAL"), (prim.uvs, "TEXCOORD_0")):
                if arr is not None:
                    _finite(arr, f"{where}.attributes.{attr}")
            for k, (dp32, dn32) in enumerate(targets):
                _finite(dp32, f"{where}.targets[{k}]")
                if dn32 is not None:
                    _finite(dn32, f"{where}.targets[{k}].NORMAL")
            material = None
            if prim.material is not None:
                material = copier.add(self.asset, prim.material, self._resolve_image)
            out.append(_Part(pos32, None if nrm is None else nrm.astype(np.float32),
                             prim.uvs, np.ascontiguousarray(tris, dtype=np.uint32), material, prim, targets,
                             extra))
        return out

    def _resolve_image(self, uri: str) -> bytes | None:
        if self.resolve is None:
            return None
        try:
            return self.resolve(uri)
        except (GltfError, UsageError, OSError) as e:
            self.warn(f"image {uri!r} cannot be read ({e}); dropped")
            return None

    def _primitive_target_names(self, mesh: int, count: int) -> list[str] | None:
        """`primitives[p].extras.targetNames` (UniVRM's VRM 0.x place; all primitives of a mesh
        share their targets, so the first list of the right length is taken)."""
        for p, prim in enumerate(self.doc["meshes"][mesh].get("primitives") or []):
            extras = prim.get("extras") if isinstance(prim, dict) else None
            names = extras.get("targetNames") if isinstance(extras, dict) else None
            if names is None:
                continue
            if isinstance(names, list) and len(names) == count and all(isinstance(n, str) for n in names):
                return list(names)
            if names != []:
                self.warn(f"meshes[{mesh}].primitives[{p}].extras.targetNames is not {count} strings; ignored")
        return None

    def target_names(self, mesh: int, count: int) -> list[str]:
        names = self.asset.morph_target_names(mesh)
        if names is None:
            names = self._primitive_target_names(mesh, count)
        if names is not None:
            return _unique_names([n or f"target_{k}" for k, n in enumerate(names)])
        by_target: dict[int, list[str]] = {}
        for e in self.vrm.expressions if self.vrm else []:
            for b in e.binds:
                if b.mesh == mesh and b.index < count:
                    by_target.setdefault(b.index, []).append(e.name)
        out = []
        for k in range(count):
            exprs = by_target.get(k, [])
            out.append(exprs[0] if len(exprs) == 1 else f"target_{k}")
        return _unique_names(out)

    # -- the whole document --------------------------------------------------------------------

    def run(self) -> ImportResult:
        local = self.local_matrices()
        order = hierarchy_order(self.parent)
        self.globals = np.empty_like(local)
        for i in order:
            p = self.parent[i]
            self.globals[i] = local[i] if p < 0 else self.globals[p] @ local[i]
        self.skeletons: dict[int, tuple[Skeleton, list[int]]] = {}
        nodes = self.arf_nodes()
        meshes: list[Mesh] = []
        skins: list[Skin] = []
        sets: list[BlendshapeSet] = []
        set_names: dict[int, list[str]] = {}
        set_of_node: dict[int, int] = {}
        set_of_mesh: dict[int, list[int]] = {}
        bindings = AnimationBindings()
        instances = self.scene_instances()
        rigid: list[tuple[int, int, int, str, str, int, dict[str, Any]]] = []
        mesh_count = {m: 0 for _, m in instances}
        for _, m in instances:
            mesh_count[m] += 1
        for node, m in instances:
            skin_index = self.nodes[node].get("skin")
            gl_mesh = self.doc["meshes"][m]
            base = gl_mesh.get("name") if isinstance(gl_mesh.get("name"), str) else None
            node_name = self.nodes[node].get("name") if isinstance(self.nodes[node].get("name"), str) else None
            label = base or node_name or f"mesh{m}"
            if mesh_count[m] > 1:
                label = f"{label}_{node_name or node}"
            copier = MaterialCopier(self._prefixed(label))
            parts = self.parts(node, m, skin_index is not None, copier)
            if not parts:
                self.warn(f"meshes[{m}] ({label}) has no triangle primitive; not imported")
                continue
            mesh_id = len(meshes)
            stem = self.mesh_names.stem(label, f"mesh{mesh_id}")
            name = label if label not in self.used_mesh_names else stem
            self.used_mesh_names.add(name)
            prims = [PrimitiveData(positions=p.positions, indices=p.triangles, normals=p.normals, uvs=p.uvs,
                                   material=p.material, attributes=p.attributes) for p in parts]
            glb = write_glb([MeshData(primitives=prims, name=name)], images=copier.images,
                            materials=copier.materials, textures=copier.textures, samplers=copier.samplers,
                            extensions_used=sorted(copier.extensions))
            glb_id = self.items.add(name, DataType.GLB, "meshes", stem, ".glb", glb)
            meshes.append(Mesh(id=mesh_id, name=name, path=f"meshes/{name}", data=[glb_id]))
            self.mesh_sources.append({"mesh": mesh_id, "node": node, "gltfMesh": m})
            skin_ref: dict[str, Any] = {}
            n_targets = len(parts[0].targets)
            if n_targets:
                set_id = len(sets)
                shape_names = self.target_names(m, n_targets)
                shape_ids = []
                for k, shape in enumerate(shape_names):
                    sprims = []
                    for part in parts:
                        dp, dn = part.targets[k]
                        normals = None
                        if dn is not None and part.normals is not None:
                            normals = _normalise(part.normals.astype(np.float64) + dn).astype(np.float32)
                        sprims.append(PrimitiveData(positions=part.positions + dp, indices=part.triangles,
                                                    normals=normals))
                    sglb = write_glb([MeshData(primitives=sprims, name=f"{name}_{shape}")])
                    shape_ids.append(self.items.add(f"{name}_{shape}", DataType.GLB, "blendshapes",
                                                    f"{stem}_{shape}", ".glb", sglb))
                bset: dict[str, Any] = {"id": set_id, "name": f"{name}_shapes", "baseMesh": mesh_id,
                                        "shapes": shape_ids}
                defaults = self.nodes[node].get("weights", gl_mesh.get("weights"))
                if isinstance(defaults, list) and any(float(w) != 0.0 for w in defaults):
                    # ARF has no default weights: kept for the exporter, reported for the player.
                    bset["defaultWeights"] = [float(w) for w in defaults]
                    self.warn(f"{label}: default morph weights {bset['defaultWeights']} are kept as "
                              "blendshapeSets[].defaultWeights; an ARF player starts from weight 0")
                sets.append(BlendshapeSet.model_validate(bset))
                set_names[set_id] = shape_names
                set_of_node[node] = set_id
                set_of_mesh.setdefault(m, []).append(set_id)
                bindings.morphs.setdefault(node, []).append(MorphTarget(set_id, n_targets))
                skin_ref["blendshapeSet"] = set_id
            if skin_index is not None:
                skel, joint_nodes = self.skeleton(skin_index)
                dense = self._weights(parts, skin_index, len(joint_nodes), f"meshes[{m}]")
                w_id = self.items.add(f"{name}_weights", DataType.DENSE, "data", f"{stem}_weights", ".bin",
                                      encode_tensor(dense))
                skins.append(Skin.model_validate({"id": len(skins), "name": f"{name}_skin", "skeleton": skel.id,
                                                  "mesh": mesh_id, "weights": w_id, **skin_ref}))
            elif (anchor := self._anchor(node)) is not None:
                rigid.append((node, anchor, mesh_id, name, stem, sum(p.positions.shape[0] for p in parts), skin_ref))
            else:
                self._check_rigid(node, label, bindings)
        self._attach_rigid(rigid, skins)
        skeletons = [sk for sk, _ in self.skeletons.values()]
        for sk, joint_nodes in self.skeletons.values():
            for j, nd in enumerate(joint_nodes):
                bindings.joints.setdefault(nd, []).append(JointTarget(sk.id, j))
                if nd not in bindings.rest:
                    bindings.rest[nd] = self._rest_trs(nd)
        mappings = self.mappings(sets, set_names, set_of_node, set_of_mesh)
        tracks = self.tracks(bindings)
        return self.assemble(nodes, meshes, skins, skeletons, sets, mappings, tracks)

    def _prefixed(self, label: str) -> Warn:
        def warn(message: str) -> None:
            self.warn(f"{label}: {message}")

        return warn

    # -- rigid attachments ---------------------------------------------------------------------

    def _bones(self) -> set[int]:
        """Nodes that move a mesh hanging below them: skin joints, VRM humanoid bones, and
        nodes with TRS animation."""
        if not hasattr(self, "_bone_set"):
            bones = set(self.animated)
            for skin in self.doc.get("skins") or []:
                bones.update(skin.get("joints") or [])
            if self.vrm is not None:
                bones.update(self.vrm.humanoid.values())
            self._bone_set = bones
        return self._bone_set

    def _anchor(self, node: int) -> int | None:
        """The nearest bone at or above an unskinned mesh node: the mesh rides on it."""
        bones = self._bones()
        p = node
        while p >= 0:
            if p in bones:
                return p
            p = self.parent[p]
        return None

    def _attach_rigid(self, rigid: list[tuple[int, int, int, str, str, int, dict[str, Any]]],
                      skins: list[Skin]) -> None:
        """Skin each rigidly attached mesh to its anchor bone with weight 1.

        The mesh is baked at its rest world transform, so the joint's inverse bind matrix is
        the inverse of the bone's rest global transform and the mesh follows the bone exactly
        as glTF moves it. An anchor that is a joint of an imported skeleton uses that
        skeleton; the others share one more skeleton (id past the glTF skins) whose joints are
        the anchors and every bone above them, so a track moving a parent bone moves them.
        """
        if not rigid:
            return
        owner: dict[int, tuple[int, int]] = {}
        for sid, (_sk, joint_nodes) in sorted(self.skeletons.items()):
            for j, nd in enumerate(joint_nodes):
                owner.setdefault(nd, (sid, j))
        extra: set[int] = set()
        bones = self._bones()
        for _node, anchor, *_ in rigid:
            if anchor in owner:
                continue
            p = anchor
            while p >= 0:
                if p in bones and p not in owner:
                    extra.add(p)
                p = self.parent[p]
        if extra:
            joints = sorted(extra, key=lambda n: (self._depth(n), n))
            sid = len(self.doc.get("skins") or [])
            ibm = _inverse(self.globals[joints])
            ibm_id = self.items.add("rigid_attachments_ibm", DataType.DENSE, "data", "rigid_attachments_ibm", ".bin",
                                    encode_tensor(ibm.reshape(len(joints), 16).astype(np.float32)))
            sk = Skeleton(id=sid, name="rigid_attachments", root=self._skeleton_root({}, joints), joints=joints,
                          inverseBindMatrix=ibm_id)
            self.skeletons[sid] = (sk, joints)
            for j, nd in enumerate(joints):
                owner[nd] = (sid, j)
        for node, anchor, mesh_id, name, stem, n_vertices, skin_ref in rigid:
            sid, j = owner[anchor]
            count = len(self.skeletons[sid][1])
            if n_vertices * count > self.limits.max_tensor_elements:
                raise LimitExceeded("max_tensor_elements", n_vertices * count, self.limits.max_tensor_elements,
                                    f"{name} skin weights [{n_vertices}, {count}]")
            dense = np.zeros((n_vertices, count), dtype=np.float32)
            dense[:, j] = 1.0
            w_id = self.items.add(f"{name}_weights", DataType.DENSE, "data", f"{stem}_weights", ".bin",
                                  encode_tensor(dense))
            skins.append(Skin.model_validate({"id": len(skins), "name": f"{name}_skin", "skeleton": sid,
                                              "mesh": mesh_id, "weights": w_id, **skin_ref}))
            self.warn(f"{name}: unskinned mesh on nodes[{node}] rides on bone nodes[{anchor}]; skinned to it with "
                      f"weight 1 (joint {j} of skeleton {sid}) so it follows the animation")

    def _depth(self, node: int) -> int:
        d, p = 0, self.parent[node]
        while p >= 0:
            d, p = d + 1, self.parent[p]
        return d

    def _check_rigid(self, node: int, label: str, bindings: AnimationBindings) -> None:
        chain = []
        p: int = node
        while p >= 0:
            chain.append(p)
            p = self.parent[p]
        moving = [c for c in chain if c in self.animated]
        for c in chain:
            bindings.unbound.setdefault(c, f"it carries the unskinned mesh {label!r}, baked at its rest "
                                           "pose (ARF meshes hang off no node)")
        if moving:
            self.warn(f"{label}: an unskinned mesh under animated node(s) {moving}; it is baked at the rest "
                      "pose and will not follow the animation")

    def _rest_trs(self, node: int) -> tuple[F64, F64, F64]:
        nd = self.nodes[node]
        m = self._matrix(node)
        if m is not None:
            t, q, s, err = decompose(m[None])
            if node in self.animated:
                self.warn(f"nodes[{node}] has a matrix and is animated (glTF forbids it); its matrix is read as TRS")
                if float(err[0]) > 1e-6:
                    self.warn(f"nodes[{node}].matrix is not a TRS (shear); its animation approximates it")
            return t[0], q[0], s[0]
        rot = self.rotations[node]
        return (np.asarray(nd.get("translation", [0.0, 0.0, 0.0]), dtype=np.float64),
                np.asarray(rot if rot is not None else [0.0, 0.0, 0.0, 1.0], dtype=np.float64),
                np.asarray(nd.get("scale", [1.0, 1.0, 1.0]), dtype=np.float64))

    # -- mappings ------------------------------------------------------------------------------

    def mappings(self, sets: list[BlendshapeSet], set_names: dict[int, list[str]], set_of_node: dict[int, int],
                 set_of_mesh: dict[int, list[int]]) -> list[MappingModel]:
        """VRM expressions and ARKit parameters -> shapes of one blendshape set.

        A mapping names shapes, not sets, and a player applies it to the set of the mesh it
        animates; so each framework maps onto one set: the one it drives most (the face).
        """
        out: list[MappingModel] = []
        expr_binds: dict[str, list[tuple[int, str, float]]] = {}
        for e in self.vrm.expressions if self.vrm else []:
            for b in e.binds:
                sid = set_of_node.get(b.node) if b.node is not None else next(iter(set_of_mesh.get(b.mesh, [])), None)
                if sid is None or b.index >= len(set_names[sid]):
                    continue
                expr_binds.setdefault(e.name, []).append((sid, set_names[sid][b.index], b.weight))
        if expr_binds:
            face = self._most([sid for binds in expr_binds.values() for sid, _, _ in binds])
            entries = [(shape, expr, w) for expr, binds in expr_binds.items() for sid, shape, w in binds if sid == face]
            self._add_mapping(out, "VRM expressions", VRM_EXPRESSIONS_URN, entries)
        arkit = set(ARKIT_BLENDSHAPES)
        named = [sid for sid, names in set_names.items() for n in names if n in arkit]
        face_sid = self._most(named) if named else None
        entries = []
        covered: set[str] = set()
        if face_sid is not None:
            for n in set_names[face_sid]:
                if n in arkit:
                    entries.append((n, n, 1.0))
                    covered.add(n)
        if expr_binds:
            face = self._most([sid for binds in expr_binds.values() for sid, _, _ in binds])
            if face_sid is None or face_sid == face:
                for expr, param, factor in arkit_correspondences(set(expr_binds)):
                    if param in covered:
                        continue
                    for sid, shape, w in expr_binds[expr]:
                        if sid == face:
                            entries.append((shape, param, factor * w))
        self._add_mapping(out, "ARKit face", ARKIT_URN, entries)
        return out

    @staticmethod
    def _most(ids: list[int]) -> int:
        counts: dict[int, int] = {}
        for i in ids:
            counts[i] = counts.get(i, 0) + 1
        return max(sorted(counts), key=lambda i: counts[i])

    @staticmethod
    def _add_mapping(out: list[MappingModel], name: str, urn: str, entries: list[tuple[str, str, float]]) -> None:
        summed: dict[tuple[str, str], float] = {}
        for source, target, w in entries:
            summed[(source, target)] = summed.get((source, target), 0.0) + w
        rows = [MappingEntry.model_validate({"id": i, "source": s, "target": t, "mappingType": "blendshape",
                                             **({} if w == 1.0 else {"weight": w})})
                for i, ((s, t), w) in enumerate(summed.items()) if w != 0.0]
        if rows:
            out.append(MappingModel(id=len(out), name=name, animationStandard=urn, version="1.0", mappings=rows))

    # -- animations ----------------------------------------------------------------------------

    def tracks(self, bindings: AnimationBindings) -> list[Track]:
        names = _Names()
        anims = self.doc.get("animations") or []
        stems = [names.stem(a.get("name") if isinstance(a.get("name"), str) else "", f"animation{i}")
                 for i, a in enumerate(anims)]
        return gltf_animations_to_tracks(self.asset, bindings, stems, rate=self.options.rate,
                                         limits=self.limits, warn=self.warn)

    # -- document ------------------------------------------------------------------------------

    def assemble(self, nodes: list[Node], meshes: list[Mesh], skins: list[Skin], skeletons: list[Skeleton],
                 sets: list[BlendshapeSet], mappings: list[MappingModel], tracks: list[Track]) -> ImportResult:
        if not meshes:
            if "VRMC_vrm_animation" in (self.doc.get("extensions") or {}):
                raise GltfError("this is a VRM Animation (.vrma): motion for a humanoid, not an avatar; add it to a "
                                "VRM-based package as a track (arf tracks import FILE.vrma --avatar PACKAGE)",
                                path="extensions.VRMC_vrm_animation")
            raise GltfError("the scene shows no triangle mesh: there is nothing to make an avatar of")
        digest = hashlib.sha256(self.data).hexdigest()
        vrm = self.vrm
        asset_info = self.doc.get("asset") or {}
        fmt = f"VRM {vrm.version}" if vrm else "glTF 2.0"
        carried = self._carried_metadata() if vrm is None else {}
        name = self.options.name or (vrm.name if vrm and vrm.name else None) or carried.get("name")
        if not name:
            stem = Path(self.filename).stem if self.filename else ""
            name = stem or "glTF avatar"
        md: dict[str, Any] = {"name": name, "id": str(uuid.uuid5(ID_NAMESPACE, digest)),
                              "age": self.options.age, "gender": self.options.gender}
        if vrm is not None:
            md["license"] = vrm.license
            md.update(vrm.metadata)
        elif "license" in carried:
            md["license"] = carried["license"]
        elif isinstance(asset_info.get("copyright"), str):
            md["copyrightInformation"] = asset_info["copyright"]
        source: dict[str, Any] = {"format": fmt, "sha256": digest}
        if isinstance(asset_info.get("generator"), str):
            source["generator"] = asset_info["generator"]
        md["source"] = source
        face = [BLENDSHAPE_URN] if sets else []
        face += [m.animationStandard for m in mappings]
        preamble = Preamble(signature="ARF", version="1.0", supportedAnimations=SupportedAnimations(
            faceAnimations=face, bodyAnimations=[BODY_URN] if skeletons else [], handAnimations=[],
            landmarkAnimations=[], textureAnimations=[]))
        lod = Lod(name=LOD_NAME, meshes=[m.id for m in meshes], skins=[s.id for s in skins],
                  skeletons=[s.id for s in skeletons], blendshapeSets=[b.id for b in sets])
        doc = Document(
            preamble=preamble,
            metadata=Metadata.model_validate(md),
            structure=Structure(assets=[Asset(id=0, name=name, isMain=True, lods=[lod])]),
            components=Components(nodes=nodes, skeletons=skeletons, skins=skins, meshes=meshes,
                                  blendshapeSets=sets, mappings=mappings),
            data=self.items.items,
            **({MEMBER: {**self.kept, "meshes": self.mesh_sources}} if self.kept else {}),
        )
        counts = {"nodes": len(nodes), "meshes": len(meshes), "skins": len(skins), "skeletons": len(skeletons),
                  "joints": sum(len(s.joints) for s in skeletons), "blendshapeSets": len(sets),
                  "shapes": sum(len(b.shapes) for b in sets), "mappings": len(mappings), "tracks": len(tracks),
                  "vertices": sum(self._vertex_count(m) for m in meshes)}
        return ImportResult(doc, dict(self.items.payload), tracks, self.warnings, fmt, digest, counts)

    def _carried_metadata(self) -> dict[str, Any]:
        """Name and licence an `arf export` put in root `extras.arf.metadata`, so a round trip
        through glTF keeps the permissions; anything that does not validate is dropped."""
        extras = self.doc.get("extras")
        arf = extras.get("arf") if isinstance(extras, dict) else None
        md = arf.get("metadata") if isinstance(arf, dict) else None
        if not isinstance(md, dict):
            return {}
        out: dict[str, Any] = {}
        if isinstance(md.get("name"), str) and md["name"]:
            out["name"] = md["name"]
        if "license" in md:
            try:
                out["license"] = License.model_validate(md["license"])
            except ValidationError:
                self.warn("extras.arf.metadata.license is not a VRM-vocabulary licence; ignored")
        return out

    def _vertex_count(self, mesh: Mesh) -> int:
        uri = self.items.items[mesh.data[0]].uri
        gl = load_gltf(self.items.payload[uri], limits=self.limits)
        return sum(p.vertex_count for p in gl.mesh_primitives(0))


# --- entry points ------------------------------------------------------------------------------


def import_gltf(
    data: bytes,
    *,
    filename: str | None = None,
    options: ImportOptions = ImportOptions(),
    resolve_uri: Callable[[str], bytes] | None = None,
) -> ImportResult:
    """Convert one glTF/GLB/VRM file (its bytes) into an ARF document and data items.

    Args:
        filename: the file's name: messages name it, and its stem names the avatar when
            neither `options.name` nor VRM meta does.
        resolve_uri: bytes of an external buffer or image URI (see `import_file`, which gives a
            resolver confined to the file's directory); without it external data is refused.

    Raises:
        GltfError: the file is malformed or hostile (the message has the JSON path).
        LimitExceeded: a count or size is over `options.limits`, before allocating.
    """
    return _Importer(bytes(data), filename, options, resolve_uri).run()


def _confined_resolver(directory: Path, limits: Limits) -> Callable[[str], bytes]:
    """External URIs of a .gltf, relative to its directory and never outside it."""
    root = directory.resolve()

    def resolve(uri: str) -> bytes:
        if re.match(r"^[A-Za-z][A-Za-z0-9+.-]*:", uri) or uri.startswith(("/", "\\")):
            raise GltfError(f"external uri {uri!r} is not a relative path; refused")
        rel = urllib.parse.unquote(uri)
        if "\\" in rel or "\0" in rel:
            raise GltfError(f"external uri {uri!r} has a backslash or NUL; refused")
        target = (root / rel).resolve()
        if not target.is_relative_to(root) or not target.is_file():
            raise GltfError(f"external uri {uri!r} is not a file inside {root}; refused")
        size = target.stat().st_size
        if size > limits.max_glb_size:
            raise LimitExceeded("max_glb_size", size, limits.max_glb_size, uri)
        return target.read_bytes()

    return resolve


def import_file(
    path: str | os.PathLike[str],
    output: str | os.PathLike[str] | None = None,
    *,
    options: ImportOptions = ImportOptions(),
) -> ImportResult:
    """Import `path` (.gltf, .glb or .vrm) and, when `output` is given, write the package there.

    External buffers and images of a .gltf are read from its directory only.

    Raises:
        UsageError: the file does not exist or is too large to read.
        GltfError, LimitExceeded: as `import_gltf`.
    """
    p = Path(path)
    if not p.is_file():
        raise UsageError(f"{p} is not a file")
    size = p.stat().st_size
    if size > options.limits.max_glb_size:
        raise LimitExceeded("max_glb_size", size, options.limits.max_glb_size, str(p))
    result = import_gltf(p.read_bytes(), filename=p.name, options=options,
                         resolve_uri=_confined_resolver(p.parent, options.limits))
    if output is not None:
        result.write(output, limits=options.limits)
    return result

