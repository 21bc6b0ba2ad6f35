"""ARF package -> glTF 2.0 binary (`arf export`), for tools that speak glTF.

The geometry comes from what arfsec itself animates (`Avatar.load`), so a glTF viewer shows
what `Animator` computes:

- ARF nodes -> glTF nodes (same tree; TRS as written, row-major `transform` transposed to a
  column-major `matrix`, decomposed into TRS when an animation targets the node, since glTF
  animates TRS only);
- each mesh of the LOD -> a glTF mesh on its own root node (no transform: a skinned mesh's
  node transform is ignored by glTF, an unskinned ARF mesh is already in avatar space), its
  primitives, materials and images as its GLB holds them;
- skin -> `JOINTS_0`/`WEIGHTS_0` with the top 4 influences, renormalised so that each vertex
  sums to 1 within the validator's tolerance; the skeleton -> a glTF skin with column-major
  inverse bind matrices;
- blendshapes -> morph targets (displacements = target - base), names in
  `mesh.extras.targetNames`, `defaultWeights` (an import of glTF's default weights) back as
  `mesh.weights`;
- stored tracks -> one glTF animation each (`arfsec.exchange.animation.track_to_animation`);
- `metadata` (licence included) -> root `extras.arf.metadata`, so permissions travel along.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from arfsec._internal.atomic import atomic_write
from arfsec.animate.frameworks import FRAMEWORKS, weight_map
from arfsec.animate.transforms import compose_trs
from arfsec.avatar import Avatar
from arfsec.codec.glb_writer import AnimationData, MeshData, NodeData, PrimitiveData, SkinData, write_glb
from arfsec.codec.gltf import GltfAsset, load_gltf
from arfsec.errors import ArfError, MalformedError
from arfsec.exchange._attributes import extra_attributes
from arfsec.exchange._materials import MaterialCopier
from arfsec.exchange.animation import decompose, track_to_animation
from arfsec.exchange.vrm_keep import MEMBER, WriteBack, write_back
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.model import LodSelection, Node
from arfsec.package import Package, Source
from arfsec.stream import decode_stream

__all__ = ["ExportResult", "export_file", "export_gltf"]

F32 = npt.NDArray[np.float32]
Warn = Callable[[str], None]


@dataclass
class ExportResult:
    glb: bytes
    warnings: list[str]
    counts: dict[str, int] = field(default_factory=dict)
    #: The asset and LOD exported (what `asset=` and `lod=` resolved to).
    selection: LodSelection | None = None

    def summary(self) -> dict[str, Any]:
        return {"size": len(self.glb), "counts": dict(self.counts), "warnings": list(self.warnings)}


def _node_local(node: Node, by_id: dict[int, Node]) -> npt.NDArray[np.float64]:
    """The node's local matrix as arfsec's loader reads it (ARF.md section 8)."""
    if node.transform is not None:
        m = np.asarray(node.transform, dtype=np.float64).reshape(4, 4)
        parent = by_id.get(node.parent) if node.parent is not None else None
        if (node.translation is not None or node.rotation is not None) and parent is not None \
                and parent.transform is not None:
            # blender2arf: an armature-space transform (docs/format-decisions.md, item 7).
            m = np.linalg.inv(np.asarray(parent.transform, dtype=np.float64).reshape(4, 4)) @ m
        return m
    return compose_trs(node.translation, node.rotation, node.scale)


def _unit_weights(w: F32) -> F32:
    """Weights whose float32 sum is 1 within glTF's tolerance: the largest absorbs the rest.

    `Avatar` sorts each row largest first, so column 0 takes `1 - sum(others)` (computed in
    float64, so the error is one float32 rounding of column 0).
    """
    out = w.astype(np.float64)
    total = out.sum(axis=1)
    has = total > 0
    out[has] /= total[has, None]
    out[has, 0] = 1.0 - out[has, 1:].sum(axis=1)
    return out.astype(np.float32)


class _Exporter:
    def __init__(self, pkg: Package, asset: str | int | None, lod: str | int | None, limits: Limits) -> None:
        self.pkg = pkg
        self.limits = limits
        self.warnings: list[str] = []
        self.avatar = Avatar.load(pkg, asset=asset, lod=lod, influences=4, limits=limits)
        self.warnings += [f"{w.path}: {w.message}" for w in self.avatar.warnings]
        self.doc = pkg.document
        self.ix = pkg.index

    def warn(self, message: str) -> None:
        self.warnings.append(message)

    # -- nodes ---------------------------------------------------------------------------------

    def nodes(self) -> tuple[list[NodeData], dict[int, int]]:
        arf_nodes = list(self.doc.components.nodes or [])
        index = {n.id: i for i, n in enumerate(arf_nodes)}
        by_id = {n.id: n for n in arf_nodes}
        children: dict[int, list[int]] = {n.id: [] for n in arf_nodes}
        for n in arf_nodes:  # `children` first (their order), then `parent` links they miss
            for c in n.children or []:
                if c in index and c not in children[n.id]:
                    children[n.id].append(c)
        for n in arf_nodes:
            if n.parent is not None and n.parent in children and n.id not in children[n.parent]:
                children[n.parent].append(n.id)
        out = []
        for n in arf_nodes:
            kids = [index[c] for c in children[n.id]]
            if n.transform is not None:
                out.append(NodeData(name=n.name, children=kids, matrix=_node_local(n, by_id)))
            else:
                rot = None
                if n.rotation is not None:
                    q = np.asarray(n.rotation, dtype=np.float64)
                    rot = q / np.linalg.norm(q)
                out.append(NodeData(name=n.name, children=kids, translation=n.translation, rotation=rot,
                                    scale=n.scale))
        return out, index

    # -- meshes --------------------------------------------------------------------------------

    def mesh_asset(self, mesh_id: int) -> GltfAsset | None:
        mesh = self.ix.meshes.get(mesh_id)
        res = self.ix.mesh_glb(mesh) if mesh is not None else None
        if res is None or res.target.type != "model/gltf-binary":
            return None
        return load_gltf(self.pkg.read_item(res.target), limits=self.limits, where=res.target.uri)

    def shape_normals(self, bset_id: int) -> list[list[F32 | None]] | None:
        """Per shape, per triangle primitive: the target GLB's normals (None without)."""
        bset = self.ix.blendshape_sets.get(bset_id)
        if bset is None:
            return None
        out = []
        for res in self.ix.shape_items(bset):
            if res is None:
                return None
            gl = load_gltf(self.pkg.read_item(res.target), limits=self.limits, where=res.target.uri)
            out.append([p.normals for p in gl.mesh_primitives(0) if p.mode == 4])
        return out

    def run(self) -> ExportResult:
        nodes, index = self.nodes()
        copier = MaterialCopier(self.warn)
        meshes: list[MeshData] = []
        skins: list[SkinData] = []
        skin_of: dict[int, int] = {}
        joint_nodes: dict[int, list[int]] = {}
        morph_nodes: dict[int, list[int]] = {}
        shape_counts: dict[int, int] = {}
        shape_names: dict[int, list[str]] = {}
        exported: dict[int, tuple[int, int]] = {}  # ARF mesh id -> (glTF mesh, glTF node)
        for md in self.avatar.meshes:
            gl = self.mesh_asset(md.mesh_id)
            prims = [p for p in gl.mesh_primitives(0) if p.mode == 4] if gl is not None else []
            counts = [p.vertex_count for p in prims] or [md.vertex_count]
            if sum(counts) != md.vertex_count:
                raise MalformedError(f"mesh {md.name}: primitives hold {sum(counts)} vertices, the loader "
                                     f"{md.vertex_count}")
            starts = np.concatenate([[0], np.cumsum(counts)]).astype(int)
            normals_of_shapes = None
            bs = md.blendshapes
            if bs is not None and prims and all(p.normals is not None for p in prims):
                normals_of_shapes = self.shape_normals(bs.id)
            parts = []
            for k, n in enumerate(counts):
                a, b = int(starts[k]), int(starts[k + 1])
                if prims:
                    p = prims[k]
                    positions, normals, uvs = p.positions, p.normals, p.uvs
                    indices = p.indices if p.indices is not None else np.arange(n, dtype=np.uint32)
                    material = copier.add(gl, p.material) if gl is not None and p.material is not None else None
                    extra = extra_attributes(gl, p, f"{md.name} primitive {k}", self.warn) if gl is not None else {}
                else:  # tensor geometry (libarf): one primitive from the loader's arrays
                    positions, normals, uvs = md.positions, md.normals, md.uvs
                    indices, material, extra = md.faces.reshape(-1), None, {}
                joints = weights = None
                if md.skin_joints is not None and md.skin_weights is not None:
                    w = _unit_weights(md.skin_weights[a:b])
                    j = np.where(w > 0, md.skin_joints[a:b], 0)
                    joints, weights = j, w
                targets = []
                if bs is not None:
                    for s in range(len(bs.names)):
                        t: dict[str, npt.ArrayLike] = {"POSITION": bs.deltas[s, a:b]}
                        sn = normals_of_shapes[s][k] if normals_of_shapes and k < len(normals_of_shapes[s]) else None
                        if sn is not None and normals is not None and sn.shape == normals.shape:
                            t["NORMAL"] = sn - normals
                        targets.append(t)
                parts.append(PrimitiveData(positions=positions, indices=indices, normals=normals, uvs=uvs,
                                           joints=joints, weights=weights, targets=targets, material=material,
                                           attributes=extra))
            defaults = None
            if bs is not None:
                shape_counts[bs.id] = len(bs.names)
                shape_names[bs.id] = bs.names
                bset = self.ix.blendshape_sets.get(bs.id)
                dw = bset.unknown_members().get("defaultWeights") if bset is not None else None
                if isinstance(dw, list) and len(dw) == len(bs.names):
                    defaults = [float(x) for x in dw]
            meshes.append(MeshData(primitives=parts, name=md.name, target_names=bs.names if bs else None,
                                   weights=defaults))
            skin = None
            if md.skeleton is not None and md.skin_joints is not None:
                skin = self.skin(md.skeleton, index, skins, skin_of, joint_nodes)
            nodes.append(NodeData(name=md.name, mesh=len(meshes) - 1, skin=skin))
            exported[md.mesh_id] = (len(meshes) - 1, len(nodes) - 1)
            if bs is not None:
                morph_nodes.setdefault(bs.id, []).append(len(nodes) - 1)
        animations = self.animations(joint_nodes, morph_nodes, shape_counts, shape_names)
        self._trs_for_animated(nodes, animations)
        md_json = self.doc.metadata.model_dump(mode="json", exclude_none=True)
        vrm = self.vrm_write_back(index, exported, copier.materials)
        for i, ext in vrm.node_extensions.items():
            nodes[i].extensions = ext
        try:
            glb = write_glb(meshes, images=copier.images, materials=copier.materials, textures=copier.textures,
                            samplers=copier.samplers,
                            extensions_used=sorted(copier.extensions | set(vrm.extensions_used)),
                            nodes=nodes, skins=skins, animations=animations, extras={"arf": {"metadata": md_json}},
                            extensions=vrm.extensions)
        except ValueError as e:  # the package holds what glTF cannot (NaN, a node graph that is no tree)
            raise MalformedError(f"the package cannot be written as glTF: {e}") from e
        summary = {"nodes": len(nodes), "meshes": len(meshes), "skins": len(skins), "animations": len(animations),
                  "morph_targets": sum(shape_counts.values()), "materials": len(copier.materials),
                  "images": len(copier.images)}
        return ExportResult(glb, self.warnings, summary, self.avatar.selection)

    def vrm_write_back(self, index: dict[int, int], exported: dict[int, tuple[int, int]],
                       materials: list[dict[str, Any]]) -> WriteBack:
        """The VRM extensions an import kept (`arfsec.exchange.vrm_keep`), renumbered."""
        kept = self.doc.unknown_members().get(MEMBER)
        if not isinstance(kept, dict):
            return WriteBack()
        mesh_nodes: dict[int, int] = {}
        gl_meshes: dict[int, int] = {}
        rows = kept.get("meshes")
        for row in rows if isinstance(rows, list) else []:
            if not isinstance(row, dict) or not isinstance(row.get("mesh"), int) or row["mesh"] not in exported:
                continue
            mesh, node = exported[row["mesh"]]
            if isinstance(row.get("node"), int):
                mesh_nodes.setdefault(row["node"], node)
            if isinstance(row.get("gltfMesh"), int):
                gl_meshes.setdefault(row["gltfMesh"], mesh)
        by_name: dict[str, int] = {}
        for i, mat in enumerate(materials):
            if isinstance(mat.get("name"), str):
                by_name.setdefault(mat["name"], i)
        names = kept.get("materials")
        mats = {i: by_name[n] for i, n in enumerate(names if isinstance(names, list) else [])
                if isinstance(n, str) and n in by_name}
        return write_back(kept, nodes=index, mesh_nodes=mesh_nodes, meshes=gl_meshes, materials=mats, warn=self.warn)

    def skin(self, sid: int, index: dict[int, int], skins: list[SkinData], skin_of: dict[int, int],
             joint_nodes: dict[int, list[int]]) -> int:
        if sid in skin_of:
            return skin_of[sid]
        sk = self.avatar.skeletons[sid]
        joints = [index[n] for n in sk.node_ids]
        skel = self.ix.skeletons.get(sid)
        root = index.get(skel.root) if skel is not None and skel.root is not None else None
        if root is not None and not self._is_common_root(root, sk.node_ids):
            root = None
        skins.append(SkinData(joints=joints, inverse_bind_matrices=sk.inverse_bind, skeleton=root, name=sk.name))
        skin_of[sid] = len(skins) - 1
        joint_nodes[sid] = joints
        return skin_of[sid]

    def _is_common_root(self, root_pos: int, joint_ids: list[int]) -> bool:
        """glTF's `skin.skeleton` must be an ancestor (or one) of every joint."""
        arf_nodes = list(self.doc.components.nodes or [])
        root_id = arf_nodes[root_pos].id
        parent = {n.id: n.parent for n in arf_nodes}
        for n in arf_nodes:
            for c in n.children or []:
                parent.setdefault(c, n.id)
        for j in joint_ids:
            cur: int | None = j
            hops = 0
            while cur is not None and cur != root_id and hops <= len(arf_nodes):
                cur = parent.get(cur)
                hops += 1
            if cur != root_id:
                return False
        return True

    # -- animations ----------------------------------------------------------------------------

    def animations(self, joint_nodes: dict[int, list[int]], morph_nodes: dict[int, list[int]],
                   shape_counts: dict[int, int], shape_names: dict[int, list[str]]) -> list[AnimationData]:
        from arfsec.tracks import peek_profile, stored_streams

        out = []
        for s in stored_streams(self.pkg):
            if s.protected:
                self.warn(f"{s.entry} is protected (encrypted); not exported")
                continue
            data = self.pkg.read_item(s.item) if s.item is not None else self.pkg.read_entry(s.entry)
            try:
                units = decode_stream(data, limits=self.limits).units
            except ArfError as e:
                self.warn(f"{s.entry}: {e.message}; not exported")
                continue
            maps = self._weight_maps(peek_profile(data), shape_names)
            name = s.item.name if s.item is not None and s.item.name else s.name
            rest = {sid: self.avatar.skeletons[sid].rest_local for sid in joint_nodes}
            anim = track_to_animation(units, name=name, joint_nodes=joint_nodes, morph_nodes=morph_nodes,
                                      shape_counts=shape_counts, weight_maps=maps, rest_local=rest,
                                      warn=self.warn)
            if anim is None:
                self.warn(f"{s.entry} animates nothing this LOD exports; not exported")
                continue
            out.append(anim)
        return out

    def _weight_maps(self, profile: str | None, shape_names: dict[int, list[str]]) -> dict[int, F32] | None:
        """Framework parameters -> shape weights, as `Animator` applies a mapped profile."""
        links = list(self.doc.components.mappings or []) + list(self.doc.components.animationLinks or [])
        link = next((m for m in links if m.animationStandard == profile), None)
        if link is None:
            return None
        entries = [(e.source, e.target, 1.0 if e.weight is None else e.weight)
                   for e in link.mappings if e.mappingType == "blendshape"]
        if not entries:
            return None
        fw = FRAMEWORKS.get(link.animationStandard)
        params = fw.parameters if fw else tuple(dict.fromkeys(t for _, t, _ in entries))
        return {sid: weight_map(names, params, entries)[0] for sid, names in shape_names.items()}

    def _trs_for_animated(self, nodes: list[NodeData], animations: list[AnimationData]) -> None:
        """glTF animates TRS only: an animated node written as a matrix is decomposed."""
        animated = {ch.node for a in animations for ch in a.channels if ch.path != "weights"}
        for i in sorted(animated):
            nd = nodes[i]
            if nd.matrix is None:
                continue
            t, q, s, err = decompose(np.asarray(nd.matrix)[None])
            if float(err[0]) > 1e-6:
                self.warn(f"node {nd.name}: its matrix has shear, which TRS cannot hold (error {float(err[0]):.2g})")
            nd.matrix = None
            nd.translation, nd.rotation, nd.scale = t[0], q[0], s[0]


def export_gltf(
    package: Package | Source,
    *,
    asset: str | int | None = None,
    lod: str | int | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> ExportResult:
    """One asset/LOD of a package as a GLB (bytes), with its stored tracks as animations.

    Raises:
        ArfError: the package cannot be loaded (the loader's errors), or is inconsistent.
    """
    if isinstance(package, Package):
        return _Exporter(package, asset, lod, limits).run()
    with Package.open(package, limits=limits) as pkg:
        return _Exporter(pkg, asset, lod, limits).run()


def export_file(
    package: Package | Source,
    output: str | os.PathLike[str],
    *,
    asset: str | int | None = None,
    lod: str | int | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> ExportResult:
    """`export_gltf`, written atomically to `output` (a .glb)."""
    result = export_gltf(package, asset=asset, lod=lod, limits=limits)
    with atomic_write(Path(output), mode=0o644) as f:
        f.write(result.glb)
    return result
