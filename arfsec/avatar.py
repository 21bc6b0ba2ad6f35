"""Load one asset/LOD of a package into the arrays that deformation consumes.

`Avatar.load()` reads only the data items of the chosen LOD (the others are never
touched), resolves every reference through `DocumentIndex`, and turns each producer's
variant into one form: float32 base vertices, uint32 triangles, top-k skin influences
renormalised, row-major inverse bind matrices, joints in evaluation order, blendshape
deltas (targets are stored as absolute positions, ARF.md section 3).

```python
from arfsec import Avatar
avatar = Avatar.load("avatar.arf", lod="high_quality")
body = avatar.meshes[0]
body.positions.shape, body.skin_joints.shape      # (V, 3), (V, 4)
```

Given an `arfsec.security.VerifiedPackage` (a `Package` whose reader checks every entry
against the signed manifest as it reads it), the loader reads each LOD entry exactly once and
uses only bytes that matched; `Avatar.verified` then says so. With a trust policy, that is
the only way to load: `Avatar.load(VerifiedPackage.open(src, policy=policy), lod=...)`.

Protected items (ARF.md section 5) are decrypted on the fly when `keys` holds their kid
(a `arfsec.security.contentkeys.KeyRing`, from a grant file or the wrapped keys); without it
the load stops with `NotLicensed`, naming the item and the kid. The loader only calls
`keys.open_item(package, item)` (`arfsec.security.itemkeys.ItemKeys`), so the crypto layer
is imported only for protected items; each is decrypted straight into one buffer that the
decoded arrays then view (no copy).

```python
ring = KeyRing.from_document(Package.open("paid.arf").document, my_x25519_key)
avatar = Avatar.load("paid.arf", lod="high_quality", keys=ring)
```
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from arfsec.animate.transforms import compose_trs, hierarchy_order
from arfsec.codec.gltf import load_gltf
from arfsec.codec.tensor import decode_sparse_weights, decode_tensor, sparse_to_dense
from arfsec.errors import LimitExceeded, MalformedError, Problem
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.model import DataItem, DataType, DocumentIndex, LodSelection, Mapping, Mesh, Metadata, Node
from arfsec.model import Skeleton as SkeletonModel
from arfsec.package import Package, Source
from arfsec.security.itemkeys import ItemKeys  # the protocol only: no crypto imported

__all__ = ["Avatar", "BlendshapeData", "ItemKeys", "LandmarkData", "MeshData", "SkeletonData", "TextureData"]

F32 = npt.NDArray[np.float32]
MatrixOrder = Literal["row", "column"]


@dataclass
class SkeletonData:
    """Joints in `Skeleton.joints` order (the AAU joint index), with evaluation order.

    `G_j = G_parent(j) . pre_j . L_j`: `pre_j` folds in nodes between a joint and its
    nearest joint ancestor (or scene root), so replacing `L_j` with an AAU matrix keeps
    them (ARF.md section 8).
    """

    id: int
    name: str
    node_ids: list[int]
    names: list[str]
    parents: list[int]  # index into the joints, -1 for a root
    order: list[int]  # parents before children
    rest_local: npt.NDArray[np.float64]  # [J, 4, 4]
    pre: npt.NDArray[np.float64]  # [J, 4, 4]
    inverse_bind: npt.NDArray[np.float64]  # [J, 4, 4]
    mappings: list[str | None] = field(default_factory=list)

    @property
    def joint_count(self) -> int:
        return len(self.node_ids)


@dataclass
class BlendshapeData:
    id: int
    name: str
    names: list[str]
    deltas: F32  # [K, V, 3]

    @property
    def density(self) -> float:
        """Fraction of (shape, vertex) pairs that move; picks the dense or sparse kernel."""
        if self.deltas.size == 0:
            return 0.0
        return float(np.count_nonzero(np.any(self.deltas != 0, axis=2)) / (self.deltas.shape[0] * self.deltas.shape[1]))


@dataclass
class LandmarkData:
    id: int
    name: str
    names: list[str]
    vertices: npt.NDArray[np.uint32] | None  # [L]
    faces: npt.NDArray[np.uint32] | None  # [L] triangle indices
    barycentrics: F32 | None  # [L, 3]


@dataclass
class TextureData:
    id: int
    name: str
    target_names: list[str]
    images: list[tuple[str, bytes]]  # (mime type, encoded bytes) per target
    material: int | None
    material_path: str | None


@dataclass
class MeshData:
    """One mesh of the LOD, with the skin, sets and data that deform it."""

    mesh_id: int
    name: str
    positions: F32  # [V, 3]
    faces: npt.NDArray[np.uint32]  # [T, 3]
    normals: F32 | None
    uvs: F32 | None
    skeleton: int | None = None  # skeleton id
    skin_joints: npt.NDArray[np.uint16] | None = None  # [V, k] joint indices
    skin_weights: F32 | None = None  # [V, k], rows sum to 1
    blendshapes: BlendshapeData | None = None
    landmarks: list[LandmarkData] = field(default_factory=list)
    textures: list[TextureData] = field(default_factory=list)

    @property
    def vertex_count(self) -> int:
        return int(self.positions.shape[0])


@dataclass
class Avatar:
    selection: LodSelection
    meshes: list[MeshData]
    skeletons: dict[int, SkeletonData]
    warnings: list[Problem]
    entries_read: list[str]
    #: Animation links (`components.mappings`, and blender2arf's `animationLinks`).
    mappings: list[Mapping] = field(default_factory=list)
    avatar_id: str = ""
    #: The document's metadata (licence included): what policies decide on.
    metadata: Metadata | None = None
    #: Loaded through a verified handle (`arfsec.security.VerifiedPackage`): every entry read
    #: matched the signed manifest; `trusted_signers` are the trusted keys that signed it.
    verified: bool = False
    trusted_signers: tuple[str, ...] = ()
    #: The factor `load(scale=...)` applied to every length; animation streams are still in the
    #: package's units, so the animator scales their translations by it too.
    scale: float = 1.0

    @classmethod
    def load(
        cls,
        package: Package | Source,
        *,
        asset: str | int | None = None,
        lod: str | int | None = None,
        influences: int = 4,
        matrix_order: MatrixOrder = "row",
        scale: float = 1.0,
        limits: Limits = DEFAULT_LIMITS,
        keys: ItemKeys | None = None,
    ) -> Avatar:
        """Load one asset's LOD. `influences` is k of the top-k skin weights.

        Args:
            matrix_order: `"column"` reads node transforms and inverse bind matrices written
                column-major by a non-conforming producer (ARF is row-major).
            scale: multiply every length by this factor; `0.01` converts libarf's
                centimetres to ARF's metres (a warning says when a mesh looks like cm).
            keys: content keys (a `KeyRing`) for the LOD's protected items. Deny by default:
                a protected item whose kid is not held stops the load with `NotLicensed`.
        """
        if not (scale > 0 and np.isfinite(scale)):
            raise ValueError("scale must be a positive finite number")
        if isinstance(package, Package):
            avatar = _Loader(package, influences, matrix_order, limits, keys).load(asset, lod)
            trust = getattr(package, "trust", None)  # a VerifiedPackage (security layer) carries one
            if trust is not None:
                avatar.verified = True
                avatar.trusted_signers = tuple(trust.trusted_signers)
        else:
            with Package.open(package, limits=limits) as pkg:
                avatar = _Loader(pkg, influences, matrix_order, limits, keys).load(asset, lod)
        if scale != 1.0:
            avatar._rescale(scale)
        return avatar

    def _rescale(self, s: float) -> None:
        # Uniform scaling conjugates every rigid transform: only translations change.
        for m in self.meshes:
            m.positions *= np.float32(s)
            if m.blendshapes is not None:
                m.blendshapes.deltas *= np.float32(s)
        for sk in self.skeletons.values():
            for mats in (sk.rest_local, sk.pre, sk.inverse_bind):
                mats[:, :3, 3] *= s
        self.scale *= s

    def mesh(self, name_or_id: str | int) -> MeshData:
        for m in self.meshes:
            if m.name == name_or_id or m.mesh_id == name_or_id:
                return m
        raise KeyError(name_or_id)


class _Loader:
    def __init__(self, pkg: Package, influences: int, matrix_order: MatrixOrder, limits: Limits,
                 keys: ItemKeys | None = None) -> None:
        if influences < 1:
            raise ValueError("influences must be at least 1")
        self.pkg = pkg
        self.ix: DocumentIndex = pkg.index
        self.k = influences
        self.column_major = matrix_order == "column"
        self.limits = limits
        self.warnings: list[Problem] = list(pkg.warnings)
        self.read: list[str] = []
        self.keys = keys
        self.budget = _LoadBudget(limits, pkg.reader.file_size)

    def warn(self, path: str, message: str) -> None:
        self.warnings.append(Problem(path, message, "warning", "load"))

    def bytes_of(self, item: DataItem) -> bytes | bytearray:
        if item.uri not in self.read:
            self.read.append(item.uri)
        if item.uri in self.pkg.reader:
            size = self.pkg.reader.info(item.uri).size
            self.budget.charge(item.byteLength if item.byteLength is not None else size - (item.offset or 0),
                               item.uri)
        if item.protection is not None:
            keys = self.keys
            if keys is None:
                # Only now is the security layer needed: an empty ring refuses with NotLicensed,
                # naming the item and its kid (deny by default).
                from arfsec.security.contentkeys import KeyRing

                keys = KeyRing()
            return keys.open_item(self.pkg, item)
        return self.pkg.read_item(item)

    def tensor(self, item: DataItem) -> npt.NDArray[np.generic]:
        return decode_tensor(self.bytes_of(item), limits=self.limits, lenient=self.pkg.mode == "lenient",
                             where=item.uri, warn=lambda m: self.warn(f"$.data[?(@.id=={item.id})]", m))

    # -- top level ------------------------------------------------------------------------------

    def load(self, asset: str | int | None, lod: str | int | None) -> Avatar:
        sel = self.ix.select(asset, lod)
        skeletons = {sid: self.skeleton(sid) for sid in sel.lod.skeletons
                     if self.ix.skeletons.get(sid) is not None}
        meshes: dict[int, MeshData] = {}
        for mid in sel.lod.meshes:
            mesh = self.ix.meshes.get(mid)
            if mesh is not None:
                meshes[mid] = self.mesh(mesh)
        for sid in sel.lod.skins:
            skin = self.ix.skins.get(sid)
            if skin is None or skin.mesh not in meshes:
                continue
            md = meshes[skin.mesh]
            if skin.skeleton not in skeletons:
                skeletons[skin.skeleton] = self.skeleton(skin.skeleton)
            self.skin(md, skin.id, skeletons[skin.skeleton])
        for bid in sel.lod.blendshapeSets:
            bset = self.ix.blendshape_sets.get(bid)
            if bset is not None and bset.baseMesh in meshes:
                meshes[bset.baseMesh].blendshapes = self.blendshapes(bid, meshes[bset.baseMesh])
        for lid in sel.lod.landmarkSets:
            ls = self.ix.landmark_sets.get(lid)
            if ls is not None and ls.baseMesh in meshes:
                meshes[ls.baseMesh].landmarks.append(self.landmarks(lid, meshes[ls.baseMesh]))
        for tid in sel.lod.textureSets:
            tex = self.textures(tid)
            target = next((m for m in meshes.values()), None)
            for sid in sel.lod.skins:
                skin = self.ix.skins.get(sid)
                if skin is not None and skin.textureSet == tid and skin.mesh in meshes:
                    target = meshes[skin.mesh]
            if target is not None:
                target.textures.append(tex)
        self._check_units(list(meshes.values()))
        c = self.pkg.document.components
        links = list(c.mappings or []) + list(c.animationLinks or [])
        meta = self.pkg.document.metadata
        return Avatar(sel, list(meshes.values()), skeletons, self.warnings, self.read, links, str(meta.id), meta)

    # -- meshes ---------------------------------------------------------------------------------

    def mesh(self, mesh: Mesh) -> MeshData:
        res = self.ix.mesh_glb(mesh)
        if res is None:
            raise MalformedError(f"mesh {mesh.id} ({mesh.name}) has no data item")
        item = res.target
        if item.type == DataType.DENSE:
            return self._tensor_mesh(mesh)
        gl = load_gltf(self.bytes_of(item), limits=self.limits, where=item.uri)
        self.budget.charge(gl.planned_bytes, item.uri)
        meshes = gl.json.get("meshes") or []
        if not meshes:
            raise MalformedError(f"{item.uri} holds no glTF mesh")
        prims = gl.mesh_primitives(0)
        pos, nrm, uv, tri = [], [], [], []
        base = 0
        for p in prims:
            if p.mode != 4:
                self.warn(f"{item.uri}", f"primitive mode {p.mode} is not triangles; skipped")
                continue
            n = p.vertex_count
            idx = p.indices if p.indices is not None else np.arange(n, dtype=np.uint32)
            pos.append(p.positions)
            nrm.append(p.normals)
            uv.append(p.uvs)
            tri.append(idx.reshape(-1, 3) + np.uint32(base))
            base += n
        if not pos:
            raise MalformedError(f"{item.uri} has no triangle primitives")
        return MeshData(
            mesh_id=mesh.id,
            name=mesh.name,
            positions=np.ascontiguousarray(np.concatenate(pos), dtype=np.float32),
            faces=np.concatenate(tri).astype(np.uint32),
            normals=np.concatenate(nrm).astype(np.float32) if all(n is not None for n in nrm) else None,  # type: ignore[arg-type]
            uvs=np.concatenate(uv).astype(np.float32) if all(u is not None for u in uv) else None,  # type: ignore[arg-type]
        )

    def _tensor_mesh(self, mesh: Mesh) -> MeshData:
        """libarf's mesh as plain tensors: positions [n, 3] then indices [t, 3] (ARF.md section 9)."""
        items = [self.ix.data.get(d) for d in mesh.data]
        if len(items) < 2 or items[0] is None or items[1] is None:
            raise MalformedError(f"mesh {mesh.id}: tensor geometry needs a positions and an indices item")
        pos = self.tensor(items[0])
        idx = self.tensor(items[1])
        if pos.ndim != 2 or pos.shape[1] != 3 or idx.ndim != 2 or idx.shape[1] != 3:
            raise MalformedError(f"mesh {mesh.id}: tensor geometry must be [n, 3] positions and [t, 3] indices")
        if idx.size and int(idx.max()) >= pos.shape[0]:
            raise MalformedError(f"mesh {mesh.id}: index {int(idx.max())} >= vertex count {pos.shape[0]}")
        return MeshData(mesh.id, mesh.name, np.array(pos, dtype=np.float32),
                        idx.astype(np.uint32), None, None)

    # -- skeletons --------------------------------------------------------------------------------

    def _node_local(self, node: Node) -> npt.NDArray[np.float64]:
        if node.transform is not None:
            m = np.asarray(node.transform, dtype=np.float64).reshape(4, 4)
            m = m.T if self.column_major else m
            if node.translation is not None or node.rotation is not None:
                # blender2arf: transform is armature space, TRS corrupted (ARF-RESEARCH 7.4 #5).
                parent = self.ix.nodes.get(node.parent) if node.parent is not None else None
                if parent is not None and parent.transform is not None:
                    pm = np.asarray(parent.transform, dtype=np.float64).reshape(4, 4)
                    pm = pm.T if self.column_major else pm
                    return np.linalg.inv(pm) @ m
            return m
        return compose_trs(node.translation, node.rotation, node.scale)

    def _parent_of(self, node_id: int) -> int | None:
        node = self.ix.nodes.get(node_id)
        if node is not None and node.parent is not None:
            return node.parent
        for n in self.pkg.document.components.nodes or []:
            if node_id in (n.children or []):
                return n.id
        return None

    def skeleton(self, sid: int) -> SkeletonData:
        skel: SkeletonModel | None = self.ix.skeletons.get(sid)
        if skel is None:
            raise MalformedError(f"no skeleton {sid}")
        joint_index = {nid: j for j, nid in enumerate(skel.joints)}
        nodes = [self.ix.nodes.get(n) for n in skel.joints]
        if any(n is None for n in nodes):
            raise MalformedError(f"skeleton {sid} names a joint that is not a node")
        J = len(skel.joints)
        parents = [-1] * J
        pre = np.repeat(np.eye(4)[None], J, axis=0)
        rest = np.empty((J, 4, 4))
        for j, node in enumerate(nodes):
            assert node is not None
            rest[j] = self._node_local(node)
            # Walk up to the nearest joint ancestor, folding intermediate nodes into `pre`.
            acc = np.eye(4)
            cur = self._parent_of(node.id)
            hops = 0
            while cur is not None and cur not in joint_index:
                inter = self.ix.nodes.get(cur)
                if inter is None or hops > len(self.ix.nodes.items):
                    break
                acc = self._node_local(inter) @ acc
                cur = self._parent_of(cur)
                hops += 1
            parents[j] = joint_index[cur] if cur is not None and cur in joint_index else -1
            pre[j] = acc
        order = hierarchy_order(parents)
        rest_global = np.empty_like(rest)
        for j in order:
            m = pre[j] @ rest[j]
            rest_global[j] = m if parents[j] < 0 else rest_global[parents[j]] @ m
        ibm: npt.NDArray[np.float64]
        if skel.inverseBindMatrix is not None:
            item = self.ix.data.get(skel.inverseBindMatrix)
            if item is None:
                raise MalformedError(f"skeleton {sid}: no inverse bind matrix item {skel.inverseBindMatrix}")
            t = self.tensor(item)
            if t.shape not in ((J, 16), (J, 4, 4)):
                raise MalformedError(f"{item.uri}: inverse bind matrices have shape {list(t.shape)}, "
                                     f"expected [{J}, 16] for {J} joints")
            ibm = np.asarray(t, dtype=np.float64).reshape(J, 4, 4)
            if self.column_major:
                ibm = ibm.transpose(0, 2, 1)
        else:
            self.warn(f"$.components.skeletons[?(@.id=={sid})]",
                      "no inverseBindMatrix: derived from the rest pose")
            b2a = all(n is not None and n.transform is not None and n.rotation is not None for n in nodes)
            if b2a:
                ibm = np.linalg.inv(np.stack([np.asarray(n.transform, dtype=np.float64).reshape(4, 4)
                                              for n in nodes if n is not None]))
            else:
                ibm = np.asarray(np.linalg.inv(rest_global), dtype=np.float64)
        return SkeletonData(
            id=sid, name=skel.name, node_ids=list(skel.joints),
            names=[n.name for n in nodes if n is not None], parents=parents, order=order,
            rest_local=rest, pre=pre, inverse_bind=ibm,
            mappings=[n.mapping for n in nodes if n is not None],
        )

    # -- skins ----------------------------------------------------------------------------------

    def skin(self, md: MeshData, skin_id: int, skel: SkeletonData) -> None:
        skin = self.ix.skins.get(skin_id)
        assert skin is not None
        items = self.ix.skin_weight_items(skin)
        path = f"$.components.skins[?(@.id=={skin_id})]"
        if any(i is None for i in items):
            raise MalformedError(f"skin {skin_id}: weight data item missing")
        V, J = md.vertex_count, skel.joint_count
        self.budget.charge(4 * V * J, f"skin {skin_id}")  # the dense weight matrix
        if len(items) == 2:  # blender2arf pair form: [V, k] joint indices + [V, k] weights
            ji = self.tensor(items[0])  # type: ignore[arg-type]
            wi = self.tensor(items[1])  # type: ignore[arg-type]
            if ji.shape != wi.shape or ji.ndim != 2:
                raise MalformedError(f"skin {skin_id}: joint and weight tensors differ in shape")
            if ji.shape[0] != V:
                self.warn(path, f"weights have {ji.shape[0]} rows but the mesh has {V} vertices "
                                "(blender2arf counts Blender vertices); the mesh is not skinned")
                return
            if ji.size and int(ji.max()) >= J:
                raise MalformedError(f"skin {skin_id}: joint index {int(ji.max())} >= {J} joints")
            dense = np.zeros((V, J), dtype=np.float32)
            np.add.at(dense, (np.repeat(np.arange(V), ji.shape[1]), ji.reshape(-1).astype(np.int64)),
                      wi.reshape(-1).astype(np.float32))
        else:
            item = items[0]
            assert item is not None
            if item.type == DataType.SPARSE:
                sw = decode_sparse_weights(self.bytes_of(item), limits=self.limits, where=item.uri)
                if sw.n_verts != V or sw.n_joints != J:
                    raise MalformedError(f"{item.uri}: sparse weights are {sw.n_verts}x{sw.n_joints}, "
                                         f"the mesh/skeleton need {V}x{J}")
                dense = sparse_to_dense(*sw, limits=self.limits)
            else:
                t = self.tensor(item)
                if t.ndim != 2 or t.shape[1] != J:
                    raise MalformedError(f"{item.uri}: weight tensor shape {list(t.shape)}, expected [{V}, {J}]")
                if t.shape[0] != V:
                    self.warn(path, f"weights have {t.shape[0]} rows but the mesh has {V} vertices; "
                                    "the mesh is not skinned")
                    return
                dense = np.asarray(t, dtype=np.float32)
        if not np.all(np.isfinite(dense)) or (dense < 0).any():
            raise MalformedError(f"skin {skin_id}: weights must be finite and non-negative")
        md.skeleton = skel.id
        md.skin_joints, md.skin_weights = top_k_influences(dense, self.k)
        if np.any(md.skin_weights.sum(axis=1) == 0):
            self.warn(path, "some vertices have no weight; they stay at the skeleton origin when skinned")

    # -- sets -----------------------------------------------------------------------------------

    def blendshapes(self, bid: int, md: MeshData) -> BlendshapeData:
        bset = self.ix.blendshape_sets.get(bid)
        assert bset is not None
        delta_item = self.ix.shape_delta_item(bset)
        if delta_item is not None:
            return self._delta_tensor(bid, bset.name, delta_item, md)
        res = self.ix.shape_items(bset)
        deltas = np.empty((len(res), md.vertex_count, 3), dtype=np.float32)
        for k, r in enumerate(res):
            if r is None:
                raise MalformedError(f"blendshape set {bid}: shape {k} has no data item")
            item = r.target
            pos = self._shape_positions(item)
            if pos.shape != md.positions.shape:
                # The reference may have hit an item of the right type but not this mesh's shape:
                # blender2arf's items are identified by their uri (ARF-RESEARCH.md 7.4 defect 2).
                fallback = self.ix.shape_by_pattern(bset, k) if self.pkg.mode == "lenient" else None
                if fallback is None or fallback is item:
                    raise MalformedError(f"{item.uri}: {pos.shape[0]} vertices, but the base mesh has "
                                         f"{md.vertex_count} (topology must match)")
                self.warn(f"$.components.blendshapeSets[?(@.id=={bid})].shapes[{k}]",
                          f"{item.uri} has {pos.shape[0]} vertices where the base mesh has {md.vertex_count}: "
                          f"not this set's shape {k}; used {fallback.uri} (blender2arf's naming)")
                item, pos = fallback, self._shape_positions(fallback)
                if pos.shape != md.positions.shape:
                    raise MalformedError(f"{item.uri}: {pos.shape[0]} vertices, but the base mesh has "
                                         f"{md.vertex_count} (topology must match)")
            np.subtract(pos, md.positions, out=deltas[k])
        names = [self.ix.shape_name(bset, k) for k in range(len(res))]
        return BlendshapeData(bid, bset.name, names, deltas)

    def _shape_positions(self, item: DataItem) -> F32:
        gl = load_gltf(self.bytes_of(item), limits=self.limits, where=item.uri)
        self.budget.charge(gl.planned_bytes, item.uri)
        return np.concatenate([p.positions for p in gl.mesh_primitives(0) if p.mode == 4])

    def _delta_tensor(self, bid: int, name: str, item: DataItem, md: MeshData) -> BlendshapeData:
        """libarf's set: one dense [S, V, 3] tensor of deltas (ARFPlayer's arf_format.h)."""
        t = self.tensor(item)
        if t.ndim != 3 or t.shape[1:] != (md.vertex_count, 3):
            raise MalformedError(f"{item.uri}: blendshape delta tensor has shape {list(t.shape)}, expected "
                                 f"[S, {md.vertex_count}, 3] for the base mesh")
        deltas = np.array(t, dtype=np.float32)
        if not np.all(np.isfinite(deltas)):
            raise MalformedError(f"{item.uri}: blendshape deltas must be finite")
        return BlendshapeData(bid, name, [f"shape{k}" for k in range(deltas.shape[0])], deltas)

    def landmarks(self, lid: int, md: MeshData) -> LandmarkData:
        ls = self.ix.landmark_sets.get(lid)
        assert ls is not None
        verts = faces = bary = None
        if ls.vertices is not None:
            item = self.ix.data.get(ls.vertices)
            assert item is not None
            verts = np.asarray(self.tensor(item)).reshape(-1).astype(np.uint32)
            if verts.size and int(verts.max()) >= md.vertex_count:
                raise MalformedError(f"landmark set {lid}: vertex {int(verts.max())} >= {md.vertex_count}")
        if ls.faces is not None and ls.barycentrics is not None:
            fi, bi = self.ix.data.get(ls.faces), self.ix.data.get(ls.barycentrics)
            assert fi is not None and bi is not None
            faces = np.asarray(self.tensor(fi)).reshape(-1).astype(np.uint32)
            bary = np.asarray(self.tensor(bi), dtype=np.float32).reshape(-1, 3)
            if faces.size and int(faces.max()) >= md.faces.shape[0]:
                raise MalformedError(f"landmark set {lid}: face {int(faces.max())} >= {md.faces.shape[0]}")
            if bary.shape[0] != faces.shape[0]:
                raise MalformedError(f"landmark set {lid}: {faces.shape[0]} faces but {bary.shape[0]} barycentrics")
        count = verts.shape[0] if verts is not None else (faces.shape[0] if faces is not None else 0)
        names = list(ls.names) if ls.names else [f"landmark{i}" for i in range(count)]
        if len(names) != count:
            raise MalformedError(f"landmark set {lid}: {len(names)} names for {count} landmarks")
        return LandmarkData(lid, ls.name, names, verts, faces, bary)

    def textures(self, tid: int) -> TextureData:
        ts = self.ix.texture_sets.get(tid)
        assert ts is not None
        images = []
        for t in ts.targets:
            item = self.ix.data.get(t.texture)
            assert item is not None
            data = self.bytes_of(item)
            images.append((item.type, bytes(data)))  # encoded images stay immutable bytes
            if isinstance(data, bytearray):  # a decrypted item: the copy above is the one kept
                data[:] = bytes(len(data))
        return TextureData(tid, ts.name, [t.name for t in ts.targets], images, ts.material, ts.materialPath)

    def _check_units(self, meshes: list[MeshData]) -> None:
        for m in meshes:
            if m.vertex_count and float(np.ptp(m.positions[:, 1])) > 25.0:
                self.warn(f"$.components.meshes[?(@.id=={m.mesh_id})]",
                          "the mesh is over 25 units tall: it looks like centimetres (libarf); ARF uses "
                          "metres. Load with scale=0.01 to convert")


class _LoadBudget:
    """Bytes one load reads and decodes, against `max_load_bytes` and `max_load_expansion`
    (per byte of the package file): charged before each read or allocation it covers."""

    def __init__(self, limits: Limits, package_size: int) -> None:
        self.limits = limits
        self.package_size = package_size
        self.used = 0
        self.ceiling = limits.max_load_bytes
        if limits.max_load_expansion * package_size < limits.max_load_bytes:
            self.ceiling = max(limits.expansion_exempt_below, int(limits.max_load_expansion * package_size))

    def charge(self, n: int, where: str) -> None:
        total = self.used + n
        if total > self.ceiling:
            if total > self.limits.max_load_bytes:
                raise LimitExceeded("max_load_bytes", total, self.limits.max_load_bytes, where)
            raise LimitExceeded("max_load_expansion", round(total / max(self.package_size, 1), 1),
                                self.limits.max_load_expansion,
                                f"{where} ({total} bytes loaded from a {self.package_size}-byte package)")
        self.used = total


def top_k_influences(dense: npt.NDArray[np.floating], k: int) -> tuple[npt.NDArray[np.uint16], F32]:
    """The k largest weights per row of a dense [V, J] matrix, renormalised to sum 1."""
    V, J = dense.shape
    k_eff = min(k, J)
    idx = np.argpartition(-dense, k_eff - 1, axis=1)[:, :k_eff] if k_eff < J else np.tile(np.arange(J), (V, 1))
    w = np.take_along_axis(dense, idx, axis=1).astype(np.float32)
    # Sort each row by weight, largest first, so truncating to fewer influences stays valid.
    o = np.argsort(-w, axis=1, kind="stable")
    idx = np.take_along_axis(idx, o, axis=1)
    w = np.take_along_axis(w, o, axis=1)
    s = w.sum(axis=1, keepdims=True)
    w = (w / np.where(s == 0, 1.0, s)).astype(np.float32)
    if k_eff < k:
        idx = np.pad(idx, ((0, 0), (0, k - k_eff)))
        w = np.pad(w, ((0, 0), (0, k - k_eff)))
    return idx.astype(np.uint16), w.astype(np.float32)

