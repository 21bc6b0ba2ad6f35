"""Whole-document rules: ids, references, hierarchy, producer variants.

Each rule reports a `Problem` at a JSON path. Producer variants (blender2arf, libarf, IDCC;
ARF-RESEARCH.md section 7 and ARF.md section 9) are *deviations*: errors in strict mode
(what we write), warnings in lenient mode (what we read). Broken references are errors in
both modes, except where a documented fallback resolves them, which lenient mode reports.
"""

from __future__ import annotations

import math
import posixpath
from collections.abc import Container, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from arfsec.errors import Problem
from arfsec.model.document import DataType, Document, Node, ShapeRef
from arfsec.model.index import DocumentIndex, IdMap

__all__ = ["Mode", "Report", "check_document", "check_entries"]

Mode = Literal["strict", "lenient"]

#: LOD names blender2arf writes; a hint for the compatibility path.
_B2A_LOD_NAMES = {"high_quality", "medium_quality", "low_quality"}
_B2A_DATA_EXTRAS = ("transform", "level")


@dataclass
class Report:
    mode: Mode
    errors: list[Problem] = field(default_factory=list)
    warnings: list[Problem] = field(default_factory=list)

    def error(self, path: str, message: str, code: str = "invalid") -> None:
        self.errors.append(Problem(path, message, "error", code))

    def warn(self, path: str, message: str, code: str = "warning") -> None:
        self.warnings.append(Problem(path, message, "warning", code))

    def deviation(self, path: str, message: str, code: str = "variant") -> None:
        """A known producer's variant: refused when strict, reported when lenient."""
        if self.mode == "strict":
            self.error(path, message, code)
        else:
            self.warn(path, message, code)

    @property
    def ok(self) -> bool:
        return not self.errors


def check_document(doc: Document, mode: Mode = "lenient") -> Report:
    """Apply every document rule; the caller decides what to do with warnings."""
    r = Report(mode)
    ix = DocumentIndex(doc)
    _check_preamble(doc, r)
    _check_metadata(doc, r)
    _check_ids(ix, r)
    _check_structure(doc, ix, r)
    _check_nodes(doc, ix, r)
    _check_skeletons(doc, ix, r)
    _check_skins(doc, ix, r)
    _check_meshes(doc, ix, r)
    _check_sets(doc, ix, r)
    _check_mappings(doc, r)
    _check_data(doc, ix, r)
    return r


def check_entries(doc: Document, entry_names: set[str], r: Report) -> None:
    """Every data uri must name an entry of the container (partial fetch relies on it)."""
    for i, item in enumerate(doc.data):
        if _is_external(item.uri):
            continue
        if item.uri not in entry_names:
            r.error(f"$.data[{i}].uri", f"{item.uri!r} is not an entry of the container", "missing_entry")


# --- sections ------------------------------------------------------------------------------


def _check_preamble(doc: Document, r: Report) -> None:
    p = doc.preamble
    if p.signature != "ARF":
        if p.signature.upper().startswith("MPEG-ARF"):
            r.deviation("$.preamble.signature", f"{p.signature!r} is blender2arf's early value; canonical is 'ARF'")
        else:
            r.error("$.preamble.signature", f"must be 'ARF', not {p.signature!r}")
    if p.version != "1.0":
        r.warn("$.preamble.version", f"version {p.version!r} is newer or older than 1.0; read as 1.0")
    if p.supportedAnimations is None:
        r.deviation("$.preamble.supportedAnimations", "required member is missing")
    else:
        extra = p.supportedAnimations.unknown_members()
        if "proprietaryAnimations" in extra:
            r.deviation(
                "$.preamble.supportedAnimations.proprietaryAnimations",
                "proprietaryAnimations inside supportedAnimations (CD placement); canonical is preamble level",
            )
        for group, urns in p.supportedAnimations:
            for j, urn in enumerate(urns if isinstance(urns, list) else []):
                if not isinstance(urn, str) or not urn:
                    r.error(f"$.preamble.supportedAnimations.{group}[{j}]", "empty framework URN")


def _check_metadata(doc: Document, r: Report) -> None:
    m = doc.metadata
    if isinstance(m.id, int):
        r.deviation("$.metadata.id", "id is a number; canonical is a string (UUID recommended)")
    elif not m.id:
        r.error("$.metadata.id", "must not be empty")
    if not math.isfinite(m.age):
        r.error("$.metadata.age", "must be a finite number")
    elif m.age == -1:
        r.warn("$.metadata.age", "-1 means unknown (libarf); policies treat the owner as a minor", "age_unknown")
    elif m.age < 0:
        r.error("$.metadata.age", f"age {m.age} is negative")
    elif isinstance(m.age, float) and not m.age.is_integer():
        r.warn("$.metadata.age", f"age {m.age} is not a whole number")


_COLLECTIONS: tuple[tuple[str, str], ...] = (
    ("nodes", "$.components.nodes"),
    ("skeletons", "$.components.skeletons"),
    ("skins", "$.components.skins"),
    ("meshes", "$.components.meshes"),
    ("blendshape_sets", "$.components.blendshapeSets"),
    ("landmark_sets", "$.components.landmarkSets"),
    ("texture_sets", "$.components.textureSets"),
    ("assets", "$.structure.assets"),
    ("protections", "$.structure.protectionConfigurations"),
)


def _check_ids(ix: DocumentIndex, r: Report) -> None:
    for attr, path in _COLLECTIONS:
        m: IdMap[Any] = getattr(ix, attr)
        for id_, pos in m.duplicates:
            r.error(f"{path}[{pos}].id", f"duplicate id {id_} (first at position {m.positions[id_]})", "duplicate_id")
    for id_, pos in ix.data.duplicates:
        # blender2arf defect 2: hash-derived ids collide; items still resolve by uri.
        r.deviation(f"$.data[{pos}].id", f"duplicate data id {id_} (first at position {ix.data.positions[id_]})",
                    "duplicate_id")
    for id_, pos in ix.mappings.duplicates:
        r.error(f"$.components.mappings[{pos}].id", f"duplicate mapping id {id_}", "duplicate_id")


def _ref_list(
    r: Report, path: str, ids: Sequence[int], target: Container[int], what: str, *, unique: bool = True
) -> None:
    seen: set[int] = set()
    for j, id_ in enumerate(ids):
        if id_ not in target:
            r.error(f"{path}[{j}]", f"no {what} with id {id_}", "dangling_reference")
        if unique and id_ in seen:
            r.error(f"{path}[{j}]", f"{what} {id_} listed twice", "duplicate_reference")
        seen.add(id_)


def _check_structure(doc: Document, ix: DocumentIndex, r: Report) -> None:
    assets = doc.structure.assets
    if not assets:
        r.error("$.structure.assets", "at least one asset is required")
    mains = [i for i, a in enumerate(assets) if a.isMain]
    if len(mains) > 1:
        r.error(f"$.structure.assets[{mains[1]}].isMain", "more than one asset is marked isMain")
    for ai, a in enumerate(assets):
        base = f"$.structure.assets[{ai}]"
        if not a.lods:
            r.error(f"{base}.lods", "an asset needs at least one LOD")
        names: set[str] = set()
        for li, lod in enumerate(a.lods):
            lp = f"{base}.lods[{li}]"
            if lod.name in names:
                r.error(f"{lp}.name", f"LOD name {lod.name!r} repeats within the asset")
            names.add(lod.name)
            _ref_list(r, f"{lp}.meshes", lod.meshes, ix.meshes, "mesh")
            _ref_list(r, f"{lp}.skins", lod.skins, ix.skins, "skin")
            _ref_list(r, f"{lp}.skeletons", lod.skeletons, ix.skeletons, "skeleton")
            _ref_list(r, f"{lp}.blendshapeSets", lod.blendshapeSets, ix.blendshape_sets, "blendshape set")
            _ref_list(r, f"{lp}.landmarkSets", lod.landmarkSets, ix.landmark_sets, "landmark set")
            _ref_list(r, f"{lp}.textureSets", lod.textureSets, ix.texture_sets, "texture set")
            lod_meshes = set(lod.meshes)
            for j, sid in enumerate(lod.skins):
                skin = ix.skins.get(sid)
                if skin is not None and skin.mesh not in lod_meshes:
                    r.deviation(f"{lp}.skins[{j}]",
                                f"skin {sid} deforms mesh {skin.mesh}, which this LOD does not list")
            if lod.name in _B2A_LOD_NAMES and not lod.meshes and lod.skins:
                r.warn(f"{lp}", "LOD lists skins but no meshes (blender2arf)", "variant")
    for pi, pc in enumerate(doc.structure.protectionConfigurations or []):
        kid = pc.kid
        if len(kid) != 32 or any(c not in "0123456789abcdef" for c in kid):
            r.error(f"$.structure.protectionConfigurations[{pi}].kid", "kid must be 16 bytes in lower-case hex")


def _has_trs(n: Node) -> bool:
    return n.translation is not None or n.rotation is not None or n.scale is not None


def _check_nodes(doc: Document, ix: DocumentIndex, r: Report) -> None:
    nodes = doc.components.nodes or []
    parent_of: dict[int, int] = {}
    for i, n in enumerate(nodes):
        base = f"$.components.nodes[{i}]"
        if n.parent is not None and n.parent not in ix.nodes:
            r.error(f"{base}.parent", f"no node with id {n.parent}", "dangling_reference")
        if n.parent == n.id:
            r.error(f"{base}.parent", "a node cannot be its own parent", "cycle")
        for j, c in enumerate(n.children or []):
            if c not in ix.nodes:
                r.error(f"{base}.children[{j}]", f"no node with id {c}", "dangling_reference")
                continue
            if c in parent_of and parent_of[c] != n.id:
                r.error(f"{base}.children[{j}]", f"node {c} is also a child of node {parent_of[c]}", "hierarchy")
            parent_of[c] = n.id
        if n.rotation is not None:
            _check_quaternion(r, f"{base}.rotation", n.rotation)
        for name, vec in (("translation", n.translation), ("scale", n.scale)):
            if vec is not None and not all(math.isfinite(x) for x in vec):
                r.error(f"{base}.{name}", "must be finite")
        if n.transform is not None:
            _check_matrix(r, f"{base}.transform", n.transform)
            if _has_trs(n):
                r.deviation(f"{base}", "node has both transform and TRS (blender2arf); transform wins")
    for i, n in enumerate(nodes):
        base = f"$.components.nodes[{i}]"
        declared = parent_of.get(n.id)
        if n.parent is not None and declared is not None and declared != n.parent:
            r.error(f"{base}.parent", f"parent {n.parent} disagrees with node {declared}'s children", "hierarchy")
        elif n.parent is not None and declared is None and n.parent in ix.nodes:
            r.deviation(f"{base}.parent", f"node {n.parent} does not list {n.id} in its children (derived)",
                        "hierarchy_derived")
        elif n.parent is None and declared is not None:
            r.deviation(f"{base}", f"node is a child of {declared} but has no parent member (derived)",
                        "hierarchy_derived")
    # Cycles: follow the union of both parent relations from every node.
    parent = {n.id: n.parent for n in nodes if n.parent is not None and n.parent in ix.nodes}
    for c, p in parent_of.items():
        parent.setdefault(c, p)
    state: dict[int, int] = {}
    for start in parent:
        path: list[int] = []
        cur: int | None = start
        while cur is not None and state.get(cur, 0) == 0:
            state[cur] = 1
            path.append(cur)
            cur = parent.get(cur)
        if cur is not None and state.get(cur) == 1:
            pos = ix.nodes.positions[cur]
            r.error(f"$.components.nodes[{pos}].parent", f"cycle in the node hierarchy through node {cur}", "cycle")
        for p in path:
            state[p] = 2


def _check_quaternion(r: Report, path: str, q: Sequence[float]) -> None:
    if not all(math.isfinite(x) for x in q):
        r.error(path, "quaternion must be finite")
        return
    norm = math.sqrt(sum(x * x for x in q))
    if norm < 1e-8:
        r.error(path, "quaternion is zero")
    elif abs(norm - 1.0) > 1e-3:
        r.warn(path, f"quaternion is not unit length (|q| = {norm:.6g}); normalised at use", "not_unit")


def _check_matrix(r: Report, path: str, m: Sequence[float]) -> None:
    if not all(math.isfinite(x) for x in m):
        r.error(path, "matrix must be finite")
        return
    if m[12:16] != [0.0, 0.0, 0.0, 1.0]:
        if m[3] == 0.0 and m[7] == 0.0 and m[11] == 0.0 and m[15] == 1.0 and any(m[12:15]):
            r.deviation(path, "translation in the last row: the matrix looks column-major (ARF is row-major)",
                        "column_major")
        else:
            r.error(path, "last row of an affine row-major matrix must be [0, 0, 0, 1]")


def _check_skeletons(doc: Document, ix: DocumentIndex, r: Report) -> None:
    for i, s in enumerate(doc.components.skeletons or []):
        base = f"$.components.skeletons[{i}]"
        _ref_list(r, f"{base}.joints", s.joints, ix.nodes, "node")
        if not s.joints:
            r.error(f"{base}.joints", "a skeleton needs at least one joint")
        if s.root is None:
            r.deviation(f"{base}.root", "root is missing")
        elif s.root not in ix.nodes:
            r.error(f"{base}.root", f"no node with id {s.root}", "dangling_reference")
        if s.inverseBindMatrix is None:
            r.deviation(f"{base}.inverseBindMatrix", "missing; derived from the rest pose (blender2arf)")
        else:
            _check_data_ref(r, ix, f"{base}.inverseBindMatrix", s.inverseBindMatrix, {DataType.DENSE})


def _check_skins(doc: Document, ix: DocumentIndex, r: Report) -> None:
    for i, s in enumerate(doc.components.skins or []):
        base = f"$.components.skins[{i}]"
        if s.mesh not in ix.meshes:
            r.error(f"{base}.mesh", f"no mesh with id {s.mesh}", "dangling_reference")
        if s.skeleton not in ix.skeletons:
            r.error(f"{base}.skeleton", f"no skeleton with id {s.skeleton}", "dangling_reference")
        if isinstance(s.weights, list):
            r.deviation(f"{base}.weights", "two tensors (joint indices, weights); canonical is one dense [V, J]")
            if len(s.weights) != 2:
                r.error(f"{base}.weights", f"pair form needs 2 data ids, got {len(s.weights)}")
            for j, (w, res) in enumerate(zip(s.weights, ix.skin_weight_resolutions(s), strict=False)):
                if res is not None and res.how is not None:
                    r.deviation(f"{base}.weights[{j}]", f"id {w} resolved {res.how}", "fallback")
                else:
                    _check_data_ref(r, ix, f"{base}.weights[{j}]", w, {DataType.DENSE})
        else:
            item = ix.data.get(s.weights)
            if item is not None and item.type == DataType.SPARSE:
                r.deviation(f"{base}.weights", "libarf sparse weight tensor; canonical is dense [V, J]")
            else:
                _check_data_ref(r, ix, f"{base}.weights", s.weights, {DataType.DENSE})
        for attr, target in (("blendshapeSet", ix.blendshape_sets), ("landmarkSet", ix.landmark_sets),
                             ("textureSet", ix.texture_sets)):
            ref = getattr(s, attr)
            if ref is not None and ref not in target:
                r.error(f"{base}.{attr}", f"no {attr} with id {ref}", "dangling_reference")


def _check_meshes(doc: Document, ix: DocumentIndex, r: Report) -> None:
    for i, m in enumerate(doc.components.meshes or []):
        base = f"$.components.meshes[{i}]"
        if not m.data:
            r.error(f"{base}.data", "a mesh needs at least one data item")
            continue
        res = ix.mesh_glb(m)
        if res is None:
            r.error(f"{base}.data[0]", f"no data item with id {m.data[0]}", "dangling_reference")
        elif res.how is not None:
            r.deviation(f"{base}.data[0]", f"resolved by {res.how}")
        elif res.target.type == DataType.DENSE:
            r.deviation(f"{base}.data", "geometry as plain tensors (libarf); canonical is a GLB")
        elif res.target.type != DataType.GLB:
            r.error(f"{base}.data[0]", f"data item {m.data[0]} has type {res.target.type!r}, not a GLB or tensor")
        for j, d in enumerate(m.data[1:], start=1):
            if d not in ix.data:
                r.error(f"{base}.data[{j}]", f"no data item with id {d}", "dangling_reference")


def _check_sets(doc: Document, ix: DocumentIndex, r: Report) -> None:
    for i, b in enumerate(doc.components.blendshapeSets or []):
        base = f"$.components.blendshapeSets[{i}]"
        if b.baseMesh not in ix.meshes:
            r.error(f"{base}.baseMesh", f"no mesh with id {b.baseMesh}", "dangling_reference")
        if any(isinstance(s, ShapeRef) for s in b.shapes):
            r.deviation(f"{base}.shapes", "shapes as objects {id, name, shape} (IDCC); canonical is data ids")
        delta = ix.shape_delta_item(b)
        if delta is not None:
            r.deviation(f"{base}.shapes", f"one dense delta tensor [S, V, 3] (data item {delta.id}, {delta.uri}: "
                                          "libarf); canonical is one GLB of absolute positions per shape")
            continue
        for j, res in enumerate(ix.shape_items(b)):
            entry = b.shapes[j]
            ref = entry.shape if isinstance(entry, ShapeRef) else entry
            if res is None:
                item = ix.data.get(ref)
                if item is None or item.type != DataType.GLB:
                    r.error(f"{base}.shapes[{j}]", f"no GLB data item with id {ref}", "dangling_reference")
                else:
                    r.error(f"{base}.shapes[{j}]", f"{ix.describe_misfit(ref, item)}; no item follows "
                                                   "blendshapes/<mesh>_<shape>.glb to fall back on", "wrong_type")
            elif res.how is not None and "IDCC" not in res.how:
                r.deviation(f"{base}.shapes[{j}]", f"id {ref} resolved {res.how}", "fallback")
    for i, ls in enumerate(doc.components.landmarkSets or []):
        base = f"$.components.landmarkSets[{i}]"
        if ls.baseMesh not in ix.meshes:
            r.error(f"{base}.baseMesh", f"no mesh with id {ls.baseMesh}", "dangling_reference")
        if ls.vertices is None and ls.faces is None:
            r.error(base, "a landmark set needs vertices, or faces with barycentrics")
        if (ls.faces is None) != (ls.barycentrics is None):
            r.error(base, "faces and barycentrics go together")
        for attr in ("vertices", "faces", "barycentrics"):
            ref = getattr(ls, attr)
            if ref is not None:
                _check_data_ref(r, ix, f"{base}.{attr}", ref, {DataType.DENSE})
    for i, ts in enumerate(doc.components.textureSets or []):
        base = f"$.components.textureSets[{i}]"
        if ts.material is not None and ts.material not in ix.data:
            r.error(f"{base}.material", f"no data item with id {ts.material}", "dangling_reference")
        if not ts.targets:
            r.error(f"{base}.targets", "a texture set needs at least one target")
        seen: set[int] = set()
        for j, t in enumerate(ts.targets):
            if t.id in seen:
                r.error(f"{base}.targets[{j}].id", f"duplicate target id {t.id}", "duplicate_id")
            seen.add(t.id)
            _check_data_ref(r, ix, f"{base}.targets[{j}].texture", t.texture,
                            {DataType.PNG, DataType.JPEG, DataType.GLB})


def _check_mappings(doc: Document, r: Report) -> None:
    c = doc.components
    if c.animationLinks is not None:
        r.deviation("$.components.animationLinks", "animationLinks is blender2arf's name; canonical is mappings")
    for key, items in (("mappings", c.mappings), ("animationLinks", c.animationLinks)):
        for i, m in enumerate(items or []):
            targets: set[str] = set()
            for j, e in enumerate(m.mappings):
                if e.weight is not None and not math.isfinite(e.weight):
                    r.error(f"$.components.{key}[{i}].mappings[{j}].weight", "must be finite")
                pair = f"{e.source}\x00{e.target}"
                if pair in targets:
                    r.error(f"$.components.{key}[{i}].mappings[{j}]", "the same source and target are mapped twice")
                targets.add(pair)


def _is_external(uri: str) -> bool:
    return uri.startswith(("http://", "https://"))


def _check_data(doc: Document, ix: DocumentIndex, r: Report) -> None:
    uris: dict[str, int] = {}
    for i, item in enumerate(doc.data):
        base = f"$.data[{i}]"
        if item.type not in DataType.CANONICAL and item.type != DataType.SPARSE:
            r.warn(f"{base}.type", f"unknown data type {item.type!r}", "unknown_type")
        uri = item.uri
        if _is_external(uri):
            r.deviation(f"{base}.uri", "external uri: the package is not self-contained")
        elif (not uri or uri.startswith("/") or "\\" in uri or ":" in uri
              or any(p in ("", ".", "..") for p in uri.split("/"))
              or posixpath.normpath(uri) != uri):
            r.error(f"{base}.uri", f"{uri!r} is not a safe relative entry name", "unsafe_uri")
        if uri.startswith("META-INF/"):
            r.error(f"{base}.uri", "META-INF/ is reserved for arfsec's security entries", "unsafe_uri")
        if uri in uris and doc.data[uris[uri]].offset is None and item.offset is None:
            r.warn(f"{base}.uri", f"same uri as data[{uris[uri]}]", "shared_uri")
        uris.setdefault(uri, i)
        for name in ("byteLength", "offset"):
            v = getattr(item, name)
            if v is not None and v < 0:
                r.error(f"{base}.{name}", "must not be negative")
        if item.protection is not None and item.protection not in ix.protections:
            r.error(f"{base}.protection", f"no protection configuration with id {item.protection}",
                    "dangling_reference")
        extra = item.unknown_members()
        for key in _B2A_DATA_EXTRAS:
            if key in extra:
                r.deviation(f"{base}.{key}", f"non-standard data member {key!r} (blender2arf)")


def _check_data_ref(r: Report, ix: DocumentIndex, path: str, ref: int, types: set[str]) -> None:
    item = ix.data.get(ref)
    if item is None:
        r.error(path, f"no data item with id {ref}", "dangling_reference")
    elif item.type not in types:
        r.error(path, f"data item {ref} has type {item.type!r}; expected {' or '.join(sorted(types))}",
                "wrong_type")
