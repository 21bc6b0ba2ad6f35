"""Export one asset/LOD in the form libarf's reader requires (ARF.md section 9).

libarf (ARFPlayer's C library) reads none of arfsec's canonical packages; section 9 lists each
refusal measured by loading our output into it. This profile writes a new package that avoids
every one of them, in this order:

1. one asset, one LOD, one of each component, all with id 0 (it reads only
   `components.*[0]`): the LOD's meshes are merged into one mesh, their blendshape sets into
   one set, their landmark sets into one set;
2. lengths in centimetres (it does not convert): every position, translation and inverse bind
   translation is scaled by 100 (a uniform scale conjugates rigid transforms, so only
   translations change);
3. mesh geometry as two dense tensors, `data/mesh_positions.bin` `[n, 3]` float32 and
   `data/mesh_indices.bin` `[t, 3]` uint32, `meshes[0].data = [positions, indices]`;
4. skin weights as its sparse tensor (`application/mpeg.arf.sparse`), vertex-major;
5. `components.nodes` equal to the skeleton's joints, parents before children, exactly one
   root: nodes between joints are folded into the joint below them, and when the skeleton
   has several roots, or a mesh is not skinned, or there is no skeleton, an identity root joint
   `arfsec_root` is added (unskinned vertices hang from it, so they stay where they are);
6. blendshape targets as GLBs of absolute positions with `UNSIGNED_INT` indices and an explicit
   `byteOffset` on every buffer view;
7. streams at `animations/joints.bin` (always), `animations/face.bin` (with a blendshape set)
   and `animations/landmarks.bin` (with a landmark set), undeclared, one CONFIG each with
   libarf's profiles (`arf-body-v1`, `arf-face-v1`, `arf-landmark-v1`, under 64 bytes), set
   id 0, one unit per frame listing every joint, every shape and every landmark: libarf
   fills an unlisted joint with identity, so the held pose is written out. The frames are
   those of one stored track (`track`, default: the first with joint samples), played through
   arfsec's own animator (mappings applied, so face weights are ARF shape weights); without
   a track, one frame of the rest pose. Landmark positions are the landmark set evaluated on
   the deformed mesh at each frame.

What it drops, and says so in `LibarfExport.dropped`: other assets and LODs, protection (a
protected LOD is exported only with its keys; the output is clear), signatures (the output is
a new, unsigned package), texture sets, UVs, normals and materials, framework mappings (face
weights are written already mapped), other stored tracks and named sequences.

```python
from arfsec import export_libarf
result = export_libarf("avatar.arf", "avatar.arfz", track="wave")
result.dropped      # ["LOD 'low_quality'", "signature (META-INF/arfsec/): ...", ...]
```
"""

from __future__ import annotations

import json
import os
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from arfsec.animate.pose import PoseSolver
from arfsec.animate.transforms import hierarchy_order
from arfsec.animator import Animator
from arfsec.avatar import Avatar, ItemKeys, MeshData, SkeletonData
from arfsec.codec.tensor import encode_sparse_weights, encode_tensor
from arfsec.errors import UsageError
from arfsec.exchange.animation import decompose
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.model import (
    Asset,
    BlendshapeSet,
    Components,
    DataItem,
    DataType,
    Document,
    LandmarkSet,
    Lod,
    Mesh,
    Node,
    Preamble,
    ShapeRef,
    Skeleton,
    Skin,
    Structure,
    SupportedAnimations,
)
from arfsec.package import Package, build_package
from arfsec.stream import BlendshapeUnit, ConfigUnit, JointUnit, LandmarkUnit, Unit, decode_stream, encode_stream

__all__ = ["LIBARF_PROFILES", "LIBARF_SCALE", "LIBARF_STREAMS", "LibarfExport", "export_libarf"]

#: libarf's lengths are centimetres; ARF's are metres.
LIBARF_SCALE = 100.0
#: CONFIG profile per stream, as libarf's writer names them (ARF.md section 9).
LIBARF_PROFILES = {"joint": "arf-body-v1", "blendshape": "arf-face-v1", "landmark": "arf-landmark-v1"}
#: Where libarf looks for each stream (undeclared in arf.json).
LIBARF_STREAMS = {"joint": "animations/joints.bin", "blendshape": "animations/face.bin",
                  "landmark": "animations/landmarks.bin"}
ROOT_NAME = "arfsec_root"

_POSITIONS, _INDICES, _WEIGHTS, _IBM = 0, 1, 2, 3
F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]


@dataclass
class LibarfExport:
    """What `export_libarf` wrote, and what the profile left out."""

    output: Path
    document: Document
    dropped: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    track: str | None = None

    def summary(self) -> dict[str, Any]:
        return {"profile": "libarf", "output": str(self.output), "track": self.track, "counts": dict(self.counts),
                "scale": LIBARF_SCALE, "dropped": list(self.dropped), "warnings": list(self.warnings)}


@dataclass
class _Joints:
    """The output skeleton: names, parents (output order), rest locals, IBMs, and a map from
    the source skeleton's joint index to the output index."""

    names: list[str]
    mappings: list[str | None]
    parents: list[int]
    rest_local: F64  # [J, 4, 4], pre folded in, metres
    inverse_bind: F64  # [J, 4, 4], metres
    index_of: dict[int, int]  # source joint -> output joint
    root: int | None  # the added identity root, if any


def export_libarf(
    package: Package | str | os.PathLike[str],
    output: str | os.PathLike[str],
    *,
    asset: str | int | None = None,
    lod: str | int | None = None,
    track: str | None = None,
    keys: ItemKeys | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> LibarfExport:
    """Write one asset/LOD of `package` as a package libarf reads (module docstring).

    Raises:
        UsageError: the LOD has no mesh, skins its meshes to two skeletons, or `track` is unknown.
        NotLicensed: the LOD is protected and `keys` holds no key for it (deny by default).
        MalformedError and its subclasses: the package is broken.
    """
    if isinstance(package, Package):
        return _Exporter(package, Path(output), limits).run(asset, lod, track, keys)
    with Package.open(package, limits=limits) as pkg:
        return _Exporter(pkg, Path(output), limits).run(asset, lod, track, keys)


class _Exporter:
    def __init__(self, pkg: Package, output: Path, limits: Limits) -> None:
        self.pkg = pkg
        self.output = output
        self.limits = limits
        self.dropped: list[str] = []
        self.warnings: list[str] = []

    def run(self, asset: str | int | None, lod: str | int | None, track: str | None,
            keys: ItemKeys | None) -> LibarfExport:
        pkg = self.pkg
        avatar = Avatar.load(pkg, asset=asset, lod=lod, keys=keys, limits=self.limits)
        if not avatar.meshes:
            raise UsageError(f"LOD {avatar.selection.lod.name!r} has no mesh: libarf needs one")
        self._note_dropped(avatar)
        meshes = avatar.meshes
        skel = self._skeleton(avatar)
        joints = self._joints(skel, any(m.skin_weights is None for m in meshes))
        bases = np.cumsum([0] + [m.vertex_count for m in meshes])
        positions = np.concatenate([m.positions for m in meshes]).astype(np.float64)
        faces = np.concatenate([m.faces.astype(np.int64) + bases[i] for i, m in enumerate(meshes)])
        shapes = [(i, m) for i, m in enumerate(meshes) if m.blendshapes is not None and m.blendshapes.names]
        shape_names = _unique([n for _, m in shapes for n in m.blendshapes.names])  # type: ignore[union-attr]
        lm_meshes = [(i, m) for i, m in enumerate(meshes) if m.landmarks]
        landmark_vertices = self._landmark_vertices(lm_meshes, bases)
        name, units = self._track(track)
        frames = self._frames(avatar, skel, joints, shapes, lm_meshes, units)

        s = LIBARF_SCALE
        items: dict[str, bytes] = {
            "data/mesh_positions.bin": encode_tensor((positions * s).astype(np.float32), limits=self.limits),
            "data/mesh_indices.bin": encode_tensor(faces.astype(np.uint32), limits=self.limits),
            "data/skin_weights.bin": self._weights(meshes, bases, skel, joints),
            "data/inv_bind_pose.bin": encode_tensor(_scaled(joints.inverse_bind).reshape(-1, 16).astype(np.float32),
                                                    limits=self.limits),
        }
        data = [DataItem(id=_POSITIONS, name="mesh_positions", type=DataType.DENSE, uri="data/mesh_positions.bin"),
                DataItem(id=_INDICES, name="mesh_indices", type=DataType.DENSE, uri="data/mesh_indices.bin"),
                DataItem(id=_WEIGHTS, name="skin_weights", type=DataType.SPARSE, uri="data/skin_weights.bin"),
                DataItem(id=_IBM, name="inverse_bind_matrices", type=DataType.DENSE, uri="data/inv_bind_pose.bin")]
        shape_ids: list[int | ShapeRef] = []
        if shapes:
            absolute = self._shape_targets(shapes, bases, positions)
            for k, nm in enumerate(shape_names):
                uri = f"blendshapes/shape_{k:03d}.glb"
                items[uri] = target_glb((absolute[k] * s).astype(np.float32), faces.astype(np.uint32))
                data.append(DataItem(id=len(data), name=nm, type=DataType.GLB, uri=uri))
                shape_ids.append(data[-1].id)
        lm_item: int | None = None
        if landmark_vertices is not None:
            items["data/landmark_vertices.bin"] = encode_tensor(landmark_vertices, limits=self.limits)
            lm_item = len(data)
            data.append(DataItem(id=lm_item, name="landmark_vertices", type=DataType.DENSE,
                                 uri="data/landmark_vertices.bin"))

        document = self._document(avatar, joints, data, shape_ids, lm_item)
        streams = self._streams(frames, len(joints.names), bool(shapes), landmark_vertices is not None)
        build_package(self.output, document, items, streams)
        counts = {"vertices": int(positions.shape[0]), "triangles": int(faces.shape[0]),
                  "joints": len(joints.names), "shapes": len(shape_ids),
                  "landmarks": 0 if landmark_vertices is None else int(landmark_vertices.shape[0]),
                  "frames": len(frames.ticks)}
        self.warnings.append(f"lengths scaled by {LIBARF_SCALE:g} to centimetres (libarf does not convert); "
                             "read it back with Avatar.load(..., scale=0.01) for metres")
        return LibarfExport(self.output, document, self.dropped, self.warnings, counts, name)

    # -- what is left out ---------------------------------------------------------------------

    def _note_dropped(self, avatar: Avatar) -> None:
        doc = self.pkg.document
        sel = avatar.selection
        for i, a in enumerate(doc.structure.assets):
            if i != sel.asset_index:
                self.dropped.append(f"asset {a.name!r} (libarf reads one asset)")
        for i, lo in enumerate(sel.asset.lods):
            if i != sel.lod_index:
                self.dropped.append(f"LOD {lo.name!r} (libarf has no LODs)")
        if doc.structure.protectionConfigurations:
            self.dropped.append("protection: the output holds the LOD's items in the clear, unprotected "
                                "(libarf ignores protection)")
        if any(n.startswith("META-INF/arfsec/") for n in self.pkg.reader.names()):
            self.dropped.append("signature (META-INF/arfsec/): the output is a new, unsigned package; sign it again")
        if any(m.textures for m in avatar.meshes):
            self.dropped.append("texture sets (libarf has no texture animation)")
        if any(m.uvs is not None or m.normals is not None for m in avatar.meshes):
            self.dropped.append("UVs, normals and materials (libarf's mesh tensors hold positions and indices)")
        if avatar.mappings:
            self.dropped.append("framework mappings (face weights are written already mapped onto the shapes)")
        if len(avatar.meshes) > 1:
            self.warnings.append(f"{len(avatar.meshes)} meshes merged into one (libarf reads one mesh)")

    # -- skeleton -----------------------------------------------------------------------------

    @staticmethod
    def _skeleton(avatar: Avatar) -> SkeletonData | None:
        used = {m.skeleton for m in avatar.meshes if m.skeleton is not None}
        if len(used) > 1:
            raise UsageError(f"the LOD skins its meshes to {len(used)} skeletons; libarf holds one")
        if used:
            return avatar.skeletons[used.pop()]
        return next(iter(avatar.skeletons.values()), None)

    @staticmethod
    def _joints(skel: SkeletonData | None, unskinned: bool) -> _Joints:
        if skel is None:
            eye = np.eye(4)[None]
            return _Joints([ROOT_NAME], [None], [-1], eye.copy(), eye.copy(), {}, 0)
        order = hierarchy_order(skel.parents)
        roots = [j for j in order if skel.parents[j] < 0]
        add_root = unskinned or len(roots) > 1
        off = 1 if add_root else 0
        index_of = {j: k + off for k, j in enumerate(order)}
        names = ([ROOT_NAME] if add_root else []) + [skel.names[j] for j in order]
        head: list[str | None] = [None] if add_root else []
        mappings = head + [skel.mappings[j] if j < len(skel.mappings) else None for j in order]
        parents = ([-1] if add_root else []) + [index_of[skel.parents[j]] if skel.parents[j] >= 0 else
                                                (0 if add_root else -1) for j in order]
        rest = np.stack(([np.eye(4)] if add_root else []) + [skel.pre[j] @ skel.rest_local[j] for j in order])
        ibm = np.stack(([np.eye(4)] if add_root else []) + [skel.inverse_bind[j] for j in order])
        return _Joints(_unique(names), mappings, parents, rest, ibm, index_of, 0 if add_root else None)

    def _weights(self, meshes: list[MeshData], bases: npt.NDArray[np.int64], skel: SkeletonData | None,
                 joints: _Joints) -> bytes:
        rows: list[npt.NDArray[np.int64]] = []
        cols: list[npt.NDArray[np.int64]] = []
        vals: list[F32] = []
        J = len(joints.names)
        for i, m in enumerate(meshes):
            V = m.vertex_count
            if m.skin_joints is None or m.skin_weights is None or skel is None:
                rows.append(np.arange(V, dtype=np.int64) + bases[i])
                cols.append(np.full(V, joints.root or 0, dtype=np.int64))
                vals.append(np.ones(V, dtype=np.float32))
                continue
            remap = np.array([joints.index_of[j] for j in range(skel.joint_count)], dtype=np.int64)
            keep = m.skin_weights > 0
            r = np.repeat(np.arange(V, dtype=np.int64), m.skin_joints.shape[1])[keep.reshape(-1)]
            rows.append(r + bases[i])
            cols.append(remap[m.skin_joints.astype(np.int64)][keep])
            vals.append(m.skin_weights[keep].astype(np.float32))
        flat = np.concatenate(rows) * J + np.concatenate(cols)
        w = np.concatenate(vals)
        o = np.argsort(flat, kind="stable")  # vertex-major, as libarf writes
        return encode_sparse_weights(int(bases[-1]), J, flat[o].astype(np.uint32), w[o])

    # -- sets ---------------------------------------------------------------------------------

    @staticmethod
    def _shape_targets(shapes: list[tuple[int, MeshData]], bases: npt.NDArray[np.int64], positions: F64) -> F64:
        """Absolute positions of the merged mesh for each shape: base + delta on its own mesh."""
        total = sum(len(m.blendshapes.names) if m.blendshapes is not None else 0 for _, m in shapes)
        out = np.repeat(positions[None], total, axis=0)
        k = 0
        for i, m in shapes:
            bs = m.blendshapes
            assert bs is not None
            n = len(bs.names)
            out[k:k + n, bases[i]:bases[i + 1]] += bs.deltas
            k += n
        return out

    def _landmark_vertices(self, lm_meshes: list[tuple[int, MeshData]],
                           bases: npt.NDArray[np.int64]) -> npt.NDArray[np.uint32] | None:
        if not lm_meshes:
            return None
        out: list[npt.NDArray[np.int64]] = []
        for i, m in lm_meshes:
            for ls in m.landmarks:
                if ls.vertices is not None:
                    out.append(ls.vertices.astype(np.int64) + bases[i])
                elif ls.faces is not None and ls.barycentrics is not None:
                    corner = np.argmax(ls.barycentrics, axis=1)
                    out.append(m.faces[ls.faces, corner].astype(np.int64) + bases[i])
                    self.warnings.append(f"landmark set {ls.name!r} is barycentric: libarf reads vertex indices, so "
                                         "each landmark is written as its face's nearest corner (the stream keeps "
                                         "the exact positions)")
        return np.concatenate(out).astype(np.uint32)

    # -- frames -------------------------------------------------------------------------------

    def _track(self, wanted: str | None) -> tuple[str | None, list[Unit]]:
        from arfsec.tracks import stored_streams  # tracks builds on the loader this module uses

        streams = [s for s in stored_streams(self.pkg) if not s.protected]
        if wanted is not None:
            chosen = next((s for s in streams if wanted in (s.name, s.entry)), None)
            if chosen is None:
                names = ", ".join(s.name for s in streams) or "none"
                raise UsageError(f"no stored track {wanted!r} (tracks: {names})")
        else:
            chosen = None
            for s in streams:
                units = self._decode(s)
                if any(isinstance(u, JointUnit) for u in units):
                    chosen = s
                    break
            if chosen is None and streams:
                chosen = streams[0]
        if chosen is None:
            self.warnings.append("no stored track: the streams hold one frame of the rest pose")
            return None, []
        others = [s.name for s in streams if s is not chosen]
        if others:
            self.dropped.append(f"tracks {', '.join(others)} (libarf reads one stream per kind; "
                                f"exported {chosen.name!r})")
        return chosen.name, self._decode(chosen)

    def _decode(self, s: Any) -> list[Unit]:
        data = self.pkg.read_item(s.item) if s.item is not None else self.pkg.read_entry(s.entry)
        return decode_stream(data, limits=self.limits).units

    def _frames(self, avatar: Avatar, skel: SkeletonData | None, joints: _Joints,
                shapes: list[tuple[int, MeshData]], lm_meshes: list[tuple[int, MeshData]],
                units: list[Unit]) -> _Frames:
        """Play the track: per distinct timestamp, the held local pose, shape weights, landmarks."""
        pose = PoseSolver(skel.parents, skel.rest_local, skel.pre, skel.inverse_bind) if skel is not None else None
        players = {i: Animator(avatar, mesh=m.mesh_id) for i, m in shapes}
        # Landmarks need only their own vertices deformed: each landmark mesh plays as a sub-mesh
        # of those vertices (skin rows and deltas cut to them), not the whole mesh per frame.
        players.update({i: Animator(_landmark_avatar(avatar, m), mesh=m.mesh_id, backend="numpy")
                        for i, m in lm_meshes})
        out = _Frames()

        def emit(ts: int) -> None:
            out.ticks.append(ts)
            out.locals.append(self._output_locals(pose, joints))
            out.weights.append(np.concatenate([players[i].shape_weights for i, _ in shapes])
                               if shapes else np.zeros(0, np.float32))
            lms = []
            for i, m in lm_meshes:
                frame = players[i].frame(ts)
                lms += [frame.landmarks[ls.id] for ls in m.landmarks]
            out.landmarks.append(np.concatenate(lms).astype(np.float64) if lms else np.zeros((0, 3)))

        pending: int | None = None
        for unit in units:
            if isinstance(unit, ConfigUnit):
                out.timescale = out.timescale or unit.timescale
                for a in players.values():
                    a.apply(unit)
                continue
            if not isinstance(unit, JointUnit | BlendshapeUnit):
                continue
            if pending is not None and unit.timestamp != pending:
                emit(pending)
            for a in _interested(players.values(), unit):
                a.apply(unit)
            if isinstance(unit, JointUnit) and pose is not None and skel is not None and unit.set_id == skel.id:
                pose.set_local(unit.indices, unit.matrices)
            pending = unit.timestamp
        if pending is not None:
            emit(pending)
        if not out.ticks:
            for a in players.values():
                a.apply(ConfigUnit(0, LIBARF_PROFILES["joint"], 30.0))
            emit(0)
        out.timescale = out.timescale or 30.0
        return out

    @staticmethod
    def _output_locals(pose: PoseSolver | None, joints: _Joints) -> F64:
        out = joints.rest_local.copy()
        if pose is not None:
            for src, dst in joints.index_of.items():
                out[dst] = pose.pre[src] @ pose.local[src]
        return _scaled(out)

    def _streams(self, frames: _Frames, n_joints: int, face: bool, landmarks: bool) -> dict[str, bytes]:
        ts = frames.timescale
        body: list[Unit] = [ConfigUnit(0, LIBARF_PROFILES["joint"], ts)]
        every = np.arange(n_joints, dtype=np.uint16)
        for t, mats in zip(frames.ticks, frames.locals, strict=True):
            body.append(JointUnit(t, 0, every, mats.reshape(n_joints, 16).astype(np.float32)))
        out = {LIBARF_STREAMS["joint"]: encode_stream(body, limits=self.limits)}
        if face:
            units: list[Unit] = [ConfigUnit(0, LIBARF_PROFILES["blendshape"], ts)]
            for t, w in zip(frames.ticks, frames.weights, strict=True):
                units.append(BlendshapeUnit(t, 0, np.arange(len(w), dtype=np.uint16), w.astype(np.float32)))
            out[LIBARF_STREAMS["blendshape"]] = encode_stream(units, limits=self.limits)
        if landmarks:
            units = [ConfigUnit(0, LIBARF_PROFILES["landmark"], ts)]
            for t, p in zip(frames.ticks, frames.landmarks, strict=True):
                units.append(LandmarkUnit(t, 0, True, np.arange(len(p), dtype=np.uint16),
                                          (p * LIBARF_SCALE).astype(np.float32)))
            out[LIBARF_STREAMS["landmark"]] = encode_stream(units, limits=self.limits)
        return out

    # -- document -----------------------------------------------------------------------------

    def _document(self, avatar: Avatar, joints: _Joints, data: list[DataItem], shape_ids: list[int | ShapeRef],
                  lm_item: int | None) -> Document:
        src = self.pkg.document
        nodes = []
        t, q, sc, err = decompose(_scaled(joints.rest_local))
        children: dict[int, list[int]] = {}
        for j, p in enumerate(joints.parents):
            if p >= 0:
                children.setdefault(p, []).append(j)
        for j, nm in enumerate(joints.names):
            extra: dict[str, Any] = {}
            if err[j] <= 1e-9 * max(1.0, float(np.abs(t[j]).max())):
                extra.update(translation=[float(x) for x in t[j]], rotation=[float(x) for x in q[j]],
                             scale=[float(x) for x in sc[j]])
            else:  # shear: TRS cannot hold it
                extra["transform"] = [float(x) for x in _scaled(joints.rest_local)[j].reshape(16)]
                self.warnings.append(f"joint {nm!r} has shear: written as a transform matrix, not TRS")
            if joints.parents[j] >= 0:
                extra["parent"] = joints.parents[j]
            if j in children:
                extra["children"] = children[j]
            if joints.mappings[j]:
                extra["mapping"] = joints.mappings[j]
            nodes.append(Node(id=j, name=nm, **extra))
        lod = Lod(name="lod0", meshes=[0], skins=[0], skeletons=[0], blendshapeSets=[0] if shape_ids else [],
                  landmarkSets=[0] if lm_item is not None else [])
        sel = avatar.selection
        supported = SupportedAnimations(bodyAnimations=[LIBARF_PROFILES["joint"]])
        if shape_ids:
            supported.faceAnimations = [LIBARF_PROFILES["blendshape"]]
        if lm_item is not None:
            supported.landmarkAnimations = [LIBARF_PROFILES["landmark"]]
        preamble = Preamble(signature="ARF", version="1.0", supportedAnimations=supported)
        if src.preamble.authenticationFeatures is not None:
            preamble.authenticationFeatures = src.preamble.authenticationFeatures
        components = Components(
            nodes=nodes,
            skeletons=[Skeleton(id=0, name="skeleton0", root=0, joints=list(range(len(nodes))),
                                inverseBindMatrix=_IBM)],
            skins=[Skin(id=0, name="skin0", skeleton=0, mesh=0, weights=_WEIGHTS)],
            meshes=[Mesh(id=0, name=sel.asset.name, data=[_POSITIONS, _INDICES])],
        )
        if shape_ids:
            components.blendshapeSets = [BlendshapeSet(id=0, name="blendshapes", baseMesh=0, shapes=list(shape_ids))]
        if lm_item is not None:
            names = [n for m in avatar.meshes for ls in m.landmarks for n in ls.names]
            components.landmarkSets = [LandmarkSet(id=0, name="landmarks", baseMesh=0, vertices=lm_item,
                                                   names=names)]
        metadata = src.metadata.model_copy(deep=True)
        return Document(preamble=preamble, metadata=metadata,
                        structure=Structure(assets=[Asset(id=0, name=sel.asset.name, isMain=True, lods=[lod])]),
                        components=components, data=data)


@dataclass
class _Frames:
    ticks: list[int] = field(default_factory=list)
    locals: list[F64] = field(default_factory=list)  # [J, 4, 4] centimetres, output joint order
    weights: list[F32] = field(default_factory=list)
    landmarks: list[F64] = field(default_factory=list)  # [L, 3] metres
    timescale: float = 0.0


def _interested(players: Iterable[Animator], unit: Unit) -> list[Animator]:
    """The animators a unit is for: its set on their mesh (an Animator refuses any other)."""
    out = []
    for a in players:
        bs = a.mesh.blendshapes
        face = isinstance(unit, BlendshapeUnit) and bs is not None and bs.id == unit.set_id
        body = (isinstance(unit, JointUnit) and a.skeleton is not None and a.pose is not None
                and a.skeleton.id == unit.set_id)
        if face or body:
            out.append(a)
    return out


def _landmark_avatar(avatar: Avatar, m: MeshData) -> Avatar:
    """An avatar whose one mesh is the vertices `m`'s landmarks use, with landmarks renumbered."""
    used: list[npt.NDArray[np.int64]] = []
    for ls in m.landmarks:
        if ls.vertices is not None:
            used.append(ls.vertices.astype(np.int64))
        if ls.faces is not None:
            used.append(m.faces[ls.faces].reshape(-1).astype(np.int64))
    keep = np.unique(np.concatenate(used)) if used else np.zeros(0, np.int64)
    new_index = np.full(m.vertex_count, -1, dtype=np.int64)
    new_index[keep] = np.arange(keep.size)
    sub_faces = np.zeros((0, 3), dtype=np.uint32)
    landmarks = []
    for ls in m.landmarks:
        faces = None
        if ls.faces is not None:
            faces = np.arange(sub_faces.shape[0], sub_faces.shape[0] + ls.faces.shape[0], dtype=np.uint32)
            sub_faces = np.concatenate([sub_faces, new_index[m.faces[ls.faces]].astype(np.uint32)])
        verts = None if ls.vertices is None else new_index[ls.vertices].astype(np.uint32)
        landmarks.append(replace(ls, vertices=verts, faces=faces))
    bs = m.blendshapes
    sub = replace(
        m, positions=np.ascontiguousarray(m.positions[keep]), faces=sub_faces, normals=None, uvs=None,
        skin_joints=None if m.skin_joints is None else np.ascontiguousarray(m.skin_joints[keep]),
        skin_weights=None if m.skin_weights is None else np.ascontiguousarray(m.skin_weights[keep]),
        blendshapes=None if bs is None else replace(bs, deltas=np.ascontiguousarray(bs.deltas[:, keep])),
        landmarks=landmarks, textures=[])
    return replace(avatar, meshes=[sub])


def _scaled(m: F64) -> F64:
    out = np.array(m, dtype=np.float64)
    out[..., :3, 3] *= LIBARF_SCALE
    return out


def _unique(names: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for n in names:
        k = seen.get(n, 0)
        seen[n] = k + 1
        out.append(n if k == 0 else f"{n}_{k}")
    return out


def target_glb(positions: F32, faces: npt.NDArray[np.uint32]) -> bytes:
    """A blendshape target as libarf reads it: POSITION, `UNSIGNED_INT` indices, and an explicit
    `byteOffset` on every buffer view (its reader refuses the shorter forms)."""
    pos = np.ascontiguousarray(positions, dtype="<f4")
    idx = np.ascontiguousarray(faces, dtype="<u4").reshape(-1)
    pos_bytes, idx_bytes = pos.tobytes(), idx.tobytes()
    doc = {
        "asset": {"version": "2.0", "generator": "arfsec libarf profile"},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "mode": 4}]}],
        "accessors": [
            {"bufferView": 0, "byteOffset": 0, "componentType": 5126, "count": int(pos.shape[0]), "type": "VEC3",
             "min": [float(x) for x in pos.min(axis=0)], "max": [float(x) for x in pos.max(axis=0)]},
            {"bufferView": 1, "byteOffset": 0, "componentType": 5125, "count": int(idx.shape[0]), "type": "SCALAR"},
        ],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(pos_bytes), "target": 34962},
            {"buffer": 0, "byteOffset": len(pos_bytes), "byteLength": len(idx_bytes), "target": 34963},
        ],
        "buffers": [{"byteLength": len(pos_bytes) + len(idx_bytes)}],
    }
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    binary = pos_bytes + idx_bytes  # both multiples of 4 bytes
    total = 12 + 8 + len(js) + 8 + len(binary)
    return (b"glTF" + struct.pack("<II", 2, total) + struct.pack("<I4s", len(js), b"JSON") + js
            + struct.pack("<I4s", len(binary), b"BIN\x00") + binary)
