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
        """Each shape's data item, in set order (that order is the AAU blendshape index)."""
        base = self.meshes.get(bset.baseMesh)
        out: list[Resolution[DataItem] | None] = []
        for pos, entry in enumerate(bset.shapes):
            ref = entry.shape if isinstance(entry, ShapeRef) else entry
            item = self.data.get(ref)
            if item is not None and item.type == DataType.GLB:
                out.append(Resolution(item, "object form (IDCC)" if isinstance(entry, ShapeRef) else None))
                continue
            out.append(self._shape_by_uri(bset, base, pos))
        return out

    def _shape_by_uri(
        self, bset: BlendshapeSet, base: Mesh | None, pos: int
    ) -> Resolution[DataItem] | None:
        # blender2arf defect 2: shape ids are random hashes; its data items live at
        # blendshapes/<mesh>_<key>.glb, in the same order as the set's shapes list.
        if base is None:
            return None
        prefix = f"blendshapes/{base.name}_"
        candidates = [d for d in self.doc.data if d.uri.startswith(prefix) and d.type == DataType.GLB]
        # Only when the files line up one to one with the set; otherwise the id is just dangling.
        if len(candidates) == len(bset.shapes) and pos < len(candidates):
            return Resolution(candidates[pos], "by uri blendshapes/<mesh>_<shape>.glb (blender2arf)")
        return None

    def shape_name(self, bset: BlendshapeSet, pos: int) -> str:
        """Readable name of shape `pos`: the object form's name, else its data item's name."""
        entry = bset.shapes[pos]
        if isinstance(entry, ShapeRef) and entry.name:
            return entry.name
        res = self.shape_items(bset)[pos]
        if res is not None and res.target.name:
            name = res.target.name
            base = self.meshes.get(bset.baseMesh)
            if base is not None and name.startswith(f"{base.name}_"):
                return name[len(base.name) + 1 :]
            return name
        return f"shape{pos}"

    def skin_weight_items(self, skin: Skin) -> list[DataItem | None]:
        ids = skin.weights if isinstance(skin.weights, list) else [skin.weights]
        return [self.data.get(i) for i in ids]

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
                add(r.target if r else None for r in self.shape_items(bset))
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
