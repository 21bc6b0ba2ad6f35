"""Members one public producer writes and another omits: derive them before the shape check.

ARF-RESEARCH.md's field tables and ARF.md section 9 name members that only some producers write.
A document missing one is not what arfsec writes, but its value follows from the rest of the
document, so reading it is a matter of filling it in and saying so. Each derivation below is a
producer variant: the caller reports it with `Report.deviation`, an error when strict (with the
reason, instead of pydantic's bare "required member is missing") and a warning when lenient.

Ordered list of derivations (path, producer that omits it, value derived):

1. `preamble.supportedAnimations` as a list of profile strings (libarf) -> the object form,
   each profile in the group its name says (`body`, `face`, `hand`, `landmark`, `texture`);
   others go to preamble-level `proprietaryAnimations`.
2. `metadata.age` (libarf) -> -1, libarf's own "unknown" (policies treat it as a minor).
3. `metadata.gender` (libarf) -> "unspecified", blender2arf's default.
4. `structure.assets[i].id` (libarf; blender2arf and IDCC write it) -> the asset's position,
   or the next free id when that position is taken by another asset.
5. `components.nodes[i].id` (the Annex A schema omits it from `required`, libarf reports) ->
   the node's position, likewise.
6. a mesh component for a LOD's `meshes` entry that names no mesh but a GLB data item carrying
   `level` (blender2arf's `--lods`: its decimated `lods/<mesh>_LOD<n>.glb` items are listed by
   data id and get no mesh component) -> `{id, name, data: [id]}` from that item.

The caller's object is never modified: a document needing a derivation is copied first.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

__all__ = ["Derived", "derive_missing"]

#: Profile-name keywords and the supportedAnimations group each selects (first match wins).
_GROUPS = (("landmark", "landmarkAnimations"), ("texture", "textureAnimations"), ("hand", "handAnimations"),
           ("face", "faceAnimations"), ("body", "bodyAnimations"))


@dataclass(frozen=True)
class Derived:
    path: str
    message: str


def _free_ids(items: list[Any]) -> tuple[set[int], int]:
    used = {x["id"] for x in items if isinstance(x, dict) and type(x.get("id")) is int}
    return used, (max(used) + 1 if used else 0)


def _derive_ids(items: Any, path: str, what: str, producer: str, out: list[Derived]) -> None:
    if not isinstance(items, list):
        return
    used, nxt = _free_ids(items)
    for i, x in enumerate(items):
        if isinstance(x, dict) and "id" not in x:
            if i not in used:
                new = i
            else:
                new, nxt = nxt, nxt + 1
            used.add(new)
            x["id"] = new
            out.append(Derived(f"{path}[{i}].id", f"{what} has no id ({producer}); derived {new} from its position"))


def _needs(obj: dict[str, Any]) -> bool:
    pre, meta = obj.get("preamble"), obj.get("metadata")
    if isinstance(pre, dict) and isinstance(pre.get("supportedAnimations"), list):
        return True
    if isinstance(meta, dict) and ("age" not in meta or "gender" not in meta):
        return True
    assets = (obj.get("structure") or {}).get("assets") if isinstance(obj.get("structure"), dict) else None
    nodes = (obj.get("components") or {}).get("nodes") if isinstance(obj.get("components"), dict) else None
    if any(isinstance(x, dict) and "id" not in x for coll in (assets, nodes) if isinstance(coll, list)
           for x in coll):
        return True
    return bool(_lod_meshes(obj))


def _lod_meshes(obj: dict[str, Any]) -> list[tuple[int, dict[str, Any]]]:
    """LOD mesh references that name no mesh but a GLB item with `level` (derivation 6)."""
    structure, components, data = obj.get("structure"), obj.get("components"), obj.get("data")
    if not (isinstance(structure, dict) and isinstance(data, list)):
        return []
    meshes = components.get("meshes") if isinstance(components, dict) else None
    # ids as written (hostile input may give a list or an object: unhashable, and no mesh id anyway)
    known = ({m.get("id") for m in meshes if isinstance(m, dict) and isinstance(m.get("id"), int | float | str)}
             if isinstance(meshes, list) else set())
    items = {d["id"]: d for d in reversed(data) if isinstance(d, dict) and type(d.get("id")) is int}
    out: dict[int, dict[str, Any]] = {}
    for a in structure.get("assets") or []:
        for lod in (a.get("lods") or []) if isinstance(a, dict) else []:
            for ref in (lod.get("meshes") or []) if isinstance(lod, dict) else []:
                item = items.get(ref) if type(ref) is int else None
                if (ref not in known and item is not None and item.get("type") == "model/gltf-binary"
                        and "level" in item and isinstance(item.get("name", ""), str)):
                    out.setdefault(ref, item)
    return sorted(out.items(), key=lambda kv: kv[0])


def derive_missing(obj: dict[str, Any]) -> tuple[dict[str, Any], list[Derived]]:
    """The document with every derivable member filled in, and what was derived (in order)."""
    if not _needs(obj):
        return obj, []
    obj = copy.deepcopy(obj)
    out: list[Derived] = []
    pre = obj.get("preamble")
    if isinstance(pre, dict) and isinstance(pre.get("supportedAnimations"), list):
        profiles = pre["supportedAnimations"]
        groups: dict[str, list[Any]] = {}
        other: list[Any] = []
        for p in profiles:
            key = next((g for word, g in _GROUPS if isinstance(p, str) and word in p.lower()), None)
            (groups.setdefault(key, []) if key is not None else other).append(p)
        pre["supportedAnimations"] = groups
        if other:
            prop = pre.setdefault("proprietaryAnimations", [])
            if isinstance(prop, list):
                prop.extend(other)
        placed = ", ".join(f"{g}: {v}" for g, v in groups.items()) or "none"
        out.append(Derived("$.preamble.supportedAnimations",
                           f"a list of profiles (libarf); canonical is an object of groups; read as {placed}"
                           + (f", proprietaryAnimations: {other}" if other else "")))
    meta = obj.get("metadata")
    if isinstance(meta, dict):
        if "age" not in meta:
            meta["age"] = -1
            out.append(Derived("$.metadata.age", "missing (libarf); derived -1, unknown: policies treat the "
                                                 "owner as a minor"))
        if "gender" not in meta:
            meta["gender"] = "unspecified"
            out.append(Derived("$.metadata.gender", "missing (libarf); derived 'unspecified'"))
    structure = obj.get("structure")
    if isinstance(structure, dict):
        _derive_ids(structure.get("assets"), "$.structure.assets", "asset", "libarf", out)
    components = obj.get("components")
    if isinstance(components, dict):
        _derive_ids(components.get("nodes"), "$.components.nodes", "node", "the Annex A schema omits it", out)
    lod_meshes = _lod_meshes(obj)
    if lod_meshes:
        if not isinstance(components, dict):
            return obj, out
        meshes = components.setdefault("meshes", [])
        if isinstance(meshes, list):
            for ref, item in lod_meshes:
                meshes.append({"id": ref, "name": item.get("name") or f"lod_mesh{ref}", "data": [ref]})
                out.append(Derived(f"$.components.meshes[{len(meshes) - 1}]",
                                   f"LODs list data item {ref} ({item.get('uri')}, level {item.get('level')}) as a "
                                   "mesh (blender2arf --lods); a mesh component was derived from it"))
    return obj, out
