"""Id lookups and reference resolution for one document.

ARF references objects by `id`, never by position (ARF.md section 1). Every consumer
(checks, avatar loader, protection selectors, partial download) resolves through this one
index, so the producer workarounds of ARF-RESEARCH.md section 7.4 (blender2arf writing
array positions as ids, hash-derived blendshape ids) live in exactly one place.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Generic, Protocol, TypeVar

from arfsec.errors import UsageError
from arfsec.model.document import (
    Asset,
    BlendshapeSet,
    DataItem,
    DataType,
    Document,
    Lod,
    Mapping,
    Mesh,
    ShapeRef,
    Skin,
)

__all__ = ["DocumentIndex", "IdMap", "LodSelection", "Resolution"]


class _HasId(Protocol):
    @property
    def id(self) -> int: ...


T = TypeVar("T", bound=_HasId)


@dataclass
class IdMap(Generic[T]):
    """First object per id, plus the ids seen more than once (reported by the checks)."""

    items: dict[int, T] = field(default_factory=dict)
    positions: dict[int, int] = field(default_factory=dict)
    duplicates: list[tuple[int, int]] = field(default_factory=list)  # (id, position)

    @classmethod
    def build(cls, objs: Sequence[T] | None) -> IdMap[T]:
        m: IdMap[T] = cls()
        for pos, obj in enumerate(objs or ()):
            if obj.id in m.items:
                m.duplicates.append((obj.id, pos))
            else:
                m.items[obj.id] = obj
                m.positions[obj.id] = pos
        return m

    def get(self, id_: int) -> T | None:
        return self.items.get(id_)

    def __contains__(self, id_: object) -> bool:
        return id_ in self.items


@dataclass(frozen=True)
class Resolution(Generic[T]):
    """A resolved reference; `how` says which fallback found it (None: by id, as specified)."""

    target: T
    how: str | None = None


@dataclass(frozen=True)
class LodSelection:
    asset: Asset
    lod: Lod
    asset_index: int
    lod_index: int


class DocumentIndex:
    def __init__(self, doc: Document) -> None:
        self.doc = doc
        c = doc.components
        self.nodes = IdMap.build(c.nodes)
        self.skeletons = IdMap.build(c.skeletons)
        self.skins = IdMap.build(c.skins)
        self.meshes = IdMap.build(c.meshes)
        self.blendshape_sets = IdMap.build(c.blendshapeSets)
        self.landmark_sets = IdMap.build(c.landmarkSets)
        self.texture_sets = IdMap.build(c.textureSets)
        self.mappings: IdMap[Mapping] = IdMap.build(list(c.mappings or []) + list(c.animationLinks or []))
        self.data = IdMap.build(doc.data)
        self.assets = IdMap.build(doc.structure.assets)
        self.protections = IdMap.build(doc.structure.protectionConfigurations)
        self._geometry: dict[int, Mesh] | None = None
        self._b2a: bool | None = None
        self._patterns: dict[int, list[DataItem]] = {}
        self.data_by_uri: dict[str, DataItem] = {}
        for item in doc.data:
            self.data_by_uri.setdefault(item.uri, item)

    # --- data references -------------------------------------------------------------------

    def data_item(self, id_: int) -> DataItem | None:
        return self.data.get(id_)

    def mesh_glb(self, mesh: Mesh) -> Resolution[DataItem] | None:
        """The mesh's primary data item (`data[0]`, a GLB or libarf's position tensor)."""
        if not mesh.data:
            return None
        ref = mesh.data[0]
        item = self.data.get(ref)
        own = self.data.get(mesh.id)
        if (item is not None and self.blender2arf and own is not None and own is not item
                and own.type == DataType.GLB):
            # blender2arf writes an array position that can equal another item's id; its mesh id
            # is the GLB's data id (ARF-RESEARCH.md 7.4 defect 1).
            return Resolution(own, f"mesh id equals data id (blender2arf), since data[0] = {ref} names "
                                   f"data item {item.id} ({item.uri}), another item")
        if item is not None:
            return Resolution(item)
        # blender2arf defect 1: an array position instead of an id.
        if 0 <= ref < len(self.doc.data):
            return Resolution(self.doc.data[ref], "array position (blender2arf)")
        item = self.data.get(mesh.id)
        if item is not None and item.type == DataType.GLB:
            return Resolution(item, "mesh id equals data id (blender2arf)")
        for item in self.doc.data:
            if item.name == mesh.name and item.type == DataType.GLB:
                return Resolution(item, "data item named like the mesh (blender2arf)")
        return None

    def shape_items(self, bset: BlendshapeSet) -> list[Resolution[DataItem] | None]:
        """Each shape's data item, in set order (that order is the AAU blendshape index).

        A reference is taken by id when it names a GLB that is no mesh's own geometry. One
        that names something else (a tensor, another mesh's GLB: blender2arf's counter ids hit
        whatever item has that number, ARF-RESEARCH.md 7.4 defect 2) falls back to the
        producer's naming, `blendshapes/<mesh>_<shape>.glb`, and `how` names both items.
        libarf's one-tensor form (`shape_delta_item`) is not a list of shapes: None for it.
        """
        out: list[Resolution[DataItem] | None] = []
        for pos, entry in enumerate(bset.shapes):
            ref = entry.shape if isinstance(entry, ShapeRef) else entry
            item = self.data.get(ref)
            fallback = self.shape_by_pattern(bset, pos)
            fits = item is not None and item.type == DataType.GLB and not self.is_mesh_geometry(item)
            # In a blender2arf document the ids are counters and hashes: only the uri identifies
            # a shape, so a GLB found by id that is not the one its naming gives is the wrong one.
            if item is not None and fits and not (self.blender2arf and fallback is not None and fallback is not item):
                out.append(Resolution(item, "object form (IDCC)" if isinstance(entry, ShapeRef) else None))
                continue
            if fallback is None:
                out.append(None)
                continue
            out.append(Resolution(fallback, f"by blender2arf's naming to {fallback.uri!r}, since "
                                            f"{self.describe_misfit(ref, item)}"))
        return out

    def describe_misfit(self, ref: int, item: DataItem | None) -> str:
        """Why a shape reference does not fit, naming the item it hit (for warnings)."""
        if item is None:
            return f"id {ref} names no data item"
        owner = self.mesh_of_geometry(item)
        if owner is not None:
            what = f"the geometry of mesh {owner.id} ({owner.name})"
        elif item.type == DataType.GLB:
            what = "a GLB whose uri is another shape's"
        else:
            what = f"type {item.type}"
        return f"id {ref} names data item {item.id} ({item.uri}, {what}), not this shape"

    @property
    def blender2arf(self) -> bool:
        """The document shows blender2arf's marks (ARF-RESEARCH.md 7.4, detection heuristic).

        Pair-form weights, nodes with both `transform` and TRS, or data items carrying
        `transform`/`level`. (Its LOD names are not a mark: arfsec's sample uses them too.)
        """
        if self._b2a is None:
            c = self.doc.components
            self._b2a = (any(isinstance(s.weights, list) for s in c.skins or [])
                         or any(n.transform is not None and (n.translation is not None or n.rotation is not None)
                                for n in c.nodes or [])
                         or any(k in d.unknown_members() for d in self.doc.data for k in ("transform", "level")))
        return self._b2a

    def shape_by_pattern(self, bset: BlendshapeSet, pos: int) -> DataItem | None:
        """Shape `pos` found by blender2arf's naming, or None when the files do not line up.

        blender2arf writes the set's shapes and their items in shape-key order, at
        `blendshapes/<mesh>_<key>.glb` (ARF-RESEARCH.md 7.1); only when exactly as many such
        items exist as the set has shapes is position `pos` taken to be shape `pos`.
        """
        key = id(bset)
        if key not in self._patterns:
            base = self.meshes.get(bset.baseMesh)
            prefix = f"blendshapes/{base.name}_" if base is not None else None
            found = [d for d in self.doc.data if prefix is not None and d.uri.startswith(prefix)
                     and d.type == DataType.GLB]
            self._patterns[key] = found if len(found) == len(bset.shapes) else []
        candidates = self._patterns[key]
        return candidates[pos] if 0 <= pos < len(candidates) else None

    def shape_delta_item(self, bset: BlendshapeSet) -> DataItem | None:
        """libarf's form: the set's one shape entry names a dense `[S, V, 3]` delta tensor.

        ARFPlayer's `arf_format.h` stores all of a set's shapes as raw deltas in one tensor
        (`data/face_blendshapes.bin`) instead of one GLB of absolute positions per shape; the
        number of shapes is the tensor's first dimension.
        """
        if len(bset.shapes) != 1:
            return None
        entry = bset.shapes[0]
        item = self.data.get(entry.shape if isinstance(entry, ShapeRef) else entry)
        return item if item is not None and item.type == DataType.DENSE else None

    def mesh_of_geometry(self, item: DataItem) -> Mesh | None:
        """The mesh whose own geometry `item` is (its resolved `data[0]`), if any."""
        if self._geometry is None:
            self._geometry = {}
            for mesh in self.doc.components.meshes or []:
                res = self.mesh_glb(mesh)
                if res is not None:
                    self._geometry.setdefault(id(res.target), mesh)
        return self._geometry.get(id(item))

    def is_mesh_geometry(self, item: DataItem) -> bool:
        return self.mesh_of_geometry(item) is not None

    def shape_name(self, bset: BlendshapeSet, pos: int) -> str:
        """Readable name of shape `pos`: the object form's name, else its data item's name."""
        entry = bset.shapes[pos]
        if isinstance(entry, ShapeRef) and entry.name:
            return entry.name
        if self.shape_delta_item(bset) is not None:
            return f"shape{pos}"
        res = self.shape_items(bset)[pos]
        if res is not None and res.target.name:
            name = res.target.name
            base = self.meshes.get(bset.baseMesh)
            if base is not None and name.startswith(f"{base.name}_"):
                return name[len(base.name) + 1 :]
            return name
        return f"shape{pos}"

    def skin_weight_items(self, skin: Skin) -> list[DataItem | None]:
        return [r.target if r is not None else None for r in self.skin_weight_resolutions(skin)]

    def skin_weight_resolutions(self, skin: Skin) -> list[Resolution[DataItem] | None]:
        """The skin's weight tensors; blender2arf's pair falls back to its naming.

        blender2arf writes `data/<mesh>_skin_joints.bin` and `..._weights.bin` (ARF-RESEARCH.md
        7.1) under counter ids that its hash-derived shape ids can collide with, so in a document
        with its marks an id whose item is not the tensor that naming gives is replaced by it.
        """
        ids = skin.weights if isinstance(skin.weights, list) else [skin.weights]
        out: list[Resolution[DataItem] | None] = []
        mesh = self.meshes.get(skin.mesh)
        for k, ref in enumerate(ids):
            item = self.data.get(ref)
            named = None
            if isinstance(skin.weights, list) and len(ids) == 2 and mesh is not None and self.blender2arf:
                named = self.data_by_uri.get(f"data/{mesh.name}_skin_{('joints', 'weights')[k]}.bin")
            if named is not None and named is not item and named.type == DataType.DENSE:
                out.append(Resolution(named, f"by blender2arf's naming to {named.uri!r}, since "
                                             f"{self.describe_misfit(ref, item).replace('this shape', 'this tensor')}"))
            else:
                out.append(Resolution(item) if item is not None else None)
        return out

    # --- LOD selection and partial access ----------------------------------------------------

    def main_asset(self) -> tuple[int, Asset]:
        assets = self.doc.structure.assets
        for i, a in enumerate(assets):
            if a.isMain:
                return i, a
        return 0, assets[0]

    def select(self, asset: str | int | None = None, lod: str | int | None = None) -> LodSelection:
        """Pick an asset (id or name; default: `isMain`, else the first) and a LOD.

        A LOD is chosen by name, or by position when given an int; the default is the
        first LOD, which by convention is the most detailed one.
        """
        assets = self.doc.structure.assets
        if asset is None:
            ai, a = self.main_asset()
        else:
            found = [(i, x) for i, x in enumerate(assets)
                     if (isinstance(asset, int) and x.id == asset) or x.name == str(asset)]
            if not found:
                names = ", ".join(f"{x.id}:{x.name}" for x in assets)
                raise UsageError(f"no asset {asset!r} (assets: {names})")
            ai, a = found[0]
        if not a.lods:
            raise UsageError(f"asset {a.name!r} has no LODs")
        if lod is None:
            li = 0
        elif isinstance(lod, int):
            if not 0 <= lod < len(a.lods):
                raise UsageError(f"asset {a.name!r} has {len(a.lods)} LODs; position {lod} is out of range")
            li = lod
        else:
            matches = [i for i, x in enumerate(a.lods) if x.name == lod]
            if not matches:
                if lod.isdigit() and int(lod) < len(a.lods):
                    matches = [int(lod)]
                else:
                    names = ", ".join(x.name for x in a.lods)
                    raise UsageError(f"asset {a.name!r} has no LOD {lod!r} (LODs: {names})")
            li = matches[0]
        return LodSelection(a, a.lods[li], ai, li)

    def lod_data_items(self, sel: LodSelection) -> list[DataItem]:
        """Every data item the LOD needs, in first-use order, without duplicates."""
        seen: dict[int, DataItem] = {}

        def add(items: Iterable[DataItem | None]) -> None:
            for item in items:
                if item is not None and id(item) not in seen:
                    seen[id(item)] = item

        lod = sel.lod
        for mid in lod.meshes:
            mesh = self.meshes.get(mid)
            if mesh is not None:
                res = self.mesh_glb(mesh)
                add([res.target if res else None])
                add(self.data.get(d) for d in mesh.data[1:])
        for sid in lod.skins:
            skin = self.skins.get(sid)
            if skin is not None:
                add(self.skin_weight_items(skin))
        for kid in lod.skeletons:
            skel = self.skeletons.get(kid)
            if skel is not None and skel.inverseBindMatrix is not None:
                add([self.data.get(skel.inverseBindMatrix)])
        for bid in lod.blendshapeSets:
            bset = self.blendshape_sets.get(bid)
            if bset is not None:
                delta = self.shape_delta_item(bset)
                add([delta] if delta is not None else (r.target if r else None for r in self.shape_items(bset)))
        for lid in lod.landmarkSets:
            ls = self.landmark_sets.get(lid)
            if ls is not None:
                add(self.data.get(d) for d in (ls.vertices, ls.faces, ls.barycentrics) if d is not None)
        for tid in lod.textureSets:
            ts = self.texture_sets.get(tid)
            if ts is not None:
                if ts.material is not None:
                    add([self.data.get(ts.material)])
                add(self.data.get(t.texture) for t in ts.targets)
        return list(seen.values())
