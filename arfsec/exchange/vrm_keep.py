"""VRM extensions arfsec does not model, kept verbatim and written back by `arf export`.

arfsec converts VRM meta (licence), the humanoid map and morph expressions; spring bones,
MToon and the 0.x material properties, first-person and look-at settings, node constraints
and the rest have no ARF counterpart. Dropping them would silently make a VRM -> ARF -> VRM
round trip a different avatar, so the importer keeps every root `VRM`/`VRMC_*` extension
and every node's `VRMC_*` extensions, as written, in the document member `arfsecVrm`
(docs/format-decisions.md E15):

    "arfsecVrm": {"version": "1.0" | "0.x",
                  "extensions": {name: object},        # root extensions, verbatim
                  "nodeExtensions": {"<node>": {name: object}},
                  "extensionsUsed": [names],
                  "meshes": [{"mesh": arf mesh id, "node": glTF node, "gltfMesh": glTF mesh}],
                  "materials": [glTF material names]}

Indices inside the kept objects are the source file's. The exporter writes them back with
every reference it can follow renumbered (nodes keep their index: ARF node ids are glTF
node indices, E1; mesh nodes, meshes and materials through the tables above); a reference
it cannot follow (a thumbnail image, 0.x texture properties) is removed or kept and named
in a warning. Root extensions that are not VRM (lights, variants, ...) and node extensions
other than `VRMC_*` are named in a warning at import: they are not carried.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["MEMBER", "WriteBack", "keep_vrm_extensions", "write_back"]

Warn = Callable[[str], None]

#: Document member holding the kept VRM extensions.
MEMBER = "arfsecVrm"


def _obj(value: Any) -> dict[str, Any]:
    return value if isinstance(value, dict) else {}


def _list(value: Any) -> list[Any]:
    return value if isinstance(value, list) else []


def _is_vrm(name: str) -> bool:
    return name == "VRM" or name.startswith("VRMC_")


def keep_vrm_extensions(doc: Mapping[str, Any], version: str | None, warn: Warn) -> dict[str, Any] | None:
    """The member to store, or None when the file has no VRM extension to keep."""
    root = _obj(doc.get("extensions"))
    kept: dict[str, Any] = {}
    for name, value in sorted(root.items()):
        if _is_vrm(name):
            kept[name] = copy.deepcopy(value)
        else:
            warn(f"extensions.{name}: root extension arfsec does not carry; dropped")
    node_ext: dict[str, Any] = {}
    for i, node in enumerate(doc.get("nodes") or []):
        ext = node.get("extensions") if isinstance(node, dict) else None
        if not isinstance(ext, dict):
            continue
        for name, value in sorted(ext.items()):
            if _is_vrm(name):
                node_ext.setdefault(str(i), {})[name] = copy.deepcopy(value)
            else:
                warn(f"nodes[{i}].extensions.{name}: node extension arfsec does not carry; dropped")
    if not kept and not node_ext:
        return None
    modelled = {"VRMC_vrm": "meta, humanoid and morph expressions", "VRM": "meta, humanoid and blend shapes"}
    for name in sorted(kept):
        what = modelled.get(name)
        why = f"arfsec converts its {what} and keeps the rest as written" if what else "arfsec does not model it"
        warn(f"extensions.{name} is kept verbatim in the document member {MEMBER} ({why}) and written back by "
             "arf export")
    if node_ext:
        names = sorted({n for e in node_ext.values() for n in e})
        warn(f"node extensions {', '.join(names)} on {len(node_ext)} node(s) are kept verbatim in {MEMBER} and "
             "written back by arf export")
    used = [n for n in doc.get("extensionsUsed") or [] if isinstance(n, str) and _is_vrm(n)]
    materials = [m.get("name") if isinstance(m, dict) and isinstance(m.get("name"), str) else None
                 for m in doc.get("materials") or []]
    return {"version": version, "extensions": kept, "nodeExtensions": node_ext, "extensionsUsed": used,
            "meshes": [], "materials": materials}


@dataclass
class WriteBack:
    """What the exporter adds to its glTF: root extensions, per-node extensions, names used."""

    extensions: dict[str, Any] = field(default_factory=dict)
    node_extensions: dict[int, dict[str, Any]] = field(default_factory=dict)
    extensions_used: list[str] = field(default_factory=list)


class _Remap:
    def __init__(self, nodes: Mapping[int, int], mesh_nodes: Mapping[int, int], meshes: Mapping[int, int],
                 materials: Mapping[int, int], warn: Warn) -> None:
        self.nodes, self.mesh_nodes, self.meshes, self.materials = nodes, mesh_nodes, meshes, materials
        self.warn = warn

    def ref(self, obj: Any, key: str, table: Mapping[int, int], where: str) -> bool:
        """Renumber `obj[key]` through `table`; False (and a warning) when it cannot."""
        if not isinstance(obj, dict) or key not in obj:
            return True
        v = obj[key]
        if isinstance(v, int) and not isinstance(v, bool) and v in table:
            obj[key] = table[v]
            return True
        self.warn(f"{where}.{key} = {v!r} refers to nothing this export writes; removed")
        return False

    def node(self, obj: Any, key: str, where: str) -> bool:
        """A node as a bone or a place (humanoid, springs, constraints): it keeps its role."""
        return self.ref(obj, key, self.nodes, where)

    def mesh_node(self, obj: Any, key: str, where: str) -> bool:
        """A node as the shower of a mesh (morph binds, first-person annotations): its mesh now
        hangs on the exported mesh node."""
        return self.ref(obj, key, self.mesh_nodes, where)

    def each(self, items: Any, where: str, fix: Callable[[dict[str, Any], str], bool]) -> list[Any]:
        out = []
        for i, item in enumerate(items if isinstance(items, list) else []):
            if isinstance(item, dict) and fix(item, f"{where}[{i}]"):
                out.append(item)
        return out


def _vrm1(ext: dict[str, Any], r: _Remap) -> None:
    hum = _obj(ext.get("humanoid")).get("humanBones")
    if isinstance(hum, dict):
        for bone in list(hum):
            if not r.node(hum[bone], "node", f"VRMC_vrm.humanoid.humanBones.{bone}"):
                del hum[bone]
    groups = _obj(ext.get("expressions"))
    for kind in ("preset", "custom"):
        for name, e in _obj(groups.get(kind)).items():
            if not isinstance(e, dict):
                continue
            where = f"VRMC_vrm.expressions.{kind}.{name}"
            if "morphTargetBinds" in e:
                e["morphTargetBinds"] = r.each(e["morphTargetBinds"], f"{where}.morphTargetBinds",
                                               lambda b, w: r.mesh_node(b, "node", w))
            for key in ("materialColorBinds", "textureTransformBinds"):
                if key in e:
                    e[key] = r.each(e[key], f"{where}.{key}", lambda b, w: r.ref(b, "material", r.materials, w))
    fp = ext.get("firstPerson")
    if isinstance(fp, dict) and "meshAnnotations" in fp:
        fp["meshAnnotations"] = r.each(fp["meshAnnotations"], "VRMC_vrm.firstPerson.meshAnnotations",
                                       lambda a, w: r.mesh_node(a, "node", w))
    meta = ext.get("meta")
    if isinstance(meta, dict) and "thumbnailImage" in meta:
        r.warn("VRMC_vrm.meta.thumbnailImage refers to an image of the source file; removed")
        del meta["thumbnailImage"]


def _vrm0(ext: dict[str, Any], r: _Remap) -> None:
    hum = ext.get("humanoid")
    if isinstance(hum, dict) and "humanBones" in hum:
        hum["humanBones"] = r.each(hum["humanBones"], "VRM.humanoid.humanBones", lambda b, w: r.node(b, "node", w))
    master = ext.get("blendShapeMaster")
    if isinstance(master, dict):
        for g, group in enumerate(_list(master.get("blendShapeGroups"))):
            if isinstance(group, dict) and "binds" in group:
                group["binds"] = r.each(group["binds"], f"VRM.blendShapeMaster.blendShapeGroups[{g}].binds",
                                        lambda b, w: r.ref(b, "mesh", r.meshes, w))
    fp = ext.get("firstPerson")
    if isinstance(fp, dict):
        if "firstPersonBone" in fp and fp["firstPersonBone"] != -1:
            r.node(fp, "firstPersonBone", "VRM.firstPerson")
        if "meshAnnotations" in fp:
            fp["meshAnnotations"] = r.each(fp["meshAnnotations"], "VRM.firstPerson.meshAnnotations",
                                           lambda a, w: r.ref(a, "mesh", r.meshes, w))
    sec = ext.get("secondaryAnimation")
    if isinstance(sec, dict):
        for g, group in enumerate(_list(sec.get("boneGroups"))):
            if not isinstance(group, dict):
                continue
            where = f"VRM.secondaryAnimation.boneGroups[{g}]"
            bones = _list(group.get("bones"))
            group["bones"] = [r.nodes[b] for b in bones if isinstance(b, int) and b in r.nodes]
            if len(group["bones"]) != len(bones):
                r.warn(f"{where}.bones: {len(bones) - len(group['bones'])} bone(s) this export does not write; removed")
            if "center" in group and group["center"] != -1:
                r.node(group, "center", where)
        for c, coll in enumerate(_list(sec.get("colliderGroups"))):
            r.node(coll, "node", f"VRM.secondaryAnimation.colliderGroups[{c}]")
    meta = ext.get("meta")
    if isinstance(meta, dict) and isinstance(meta.get("texture"), int) and meta["texture"] >= 0:
        r.warn("VRM.meta.texture refers to a texture of the source file; removed")
        del meta["texture"]
    if ext.get("materialProperties"):
        r.warn("VRM.materialProperties are written back as they were; their textureProperties name the source "
               "file's texture indices")


def _springbone(ext: dict[str, Any], r: _Remap) -> None:
    for c, coll in enumerate(_list(ext.get("colliders"))):
        r.node(coll, "node", f"VRMC_springBone.colliders[{c}]")
    for s, spring in enumerate(_list(ext.get("springs"))):
        if not isinstance(spring, dict):
            continue
        where = f"VRMC_springBone.springs[{s}]"
        if "joints" in spring:
            spring["joints"] = r.each(spring["joints"], f"{where}.joints", lambda j, w: r.node(j, "node", w))
        if "center" in spring:
            r.node(spring, "center", where)


def _constraint(ext: dict[str, Any], r: _Remap, where: str) -> bool:
    c = _obj(ext.get("constraint"))
    return all(r.node(v, "source", f"{where}.constraint.{k}") for k, v in c.items())


def write_back(kept: Mapping[str, Any], *, nodes: Mapping[int, int], mesh_nodes: Mapping[int, int],
               meshes: Mapping[int, int], materials: Mapping[int, int], warn: Warn) -> WriteBack:
    """The kept extensions with their references renumbered for the exported file.

    Args:
        nodes: source glTF node (= ARF node id) -> exported node index.
        mesh_nodes: source mesh node -> exported node showing its mesh.
        meshes: source glTF mesh -> exported mesh index.
        materials: source material index -> exported material index.
    """
    r = _Remap(nodes, mesh_nodes, meshes, materials, warn)
    out = WriteBack()
    exts = _obj(kept.get("extensions"))
    for name, value in sorted(exts.items()):
        ext = copy.deepcopy(value)
        if not isinstance(ext, dict):
            continue
        if name == "VRMC_vrm":
            _vrm1(ext, r)
        elif name == "VRM":
            _vrm0(ext, r)
        elif name == "VRMC_springBone":
            _springbone(ext, r)
        out.extensions[name] = ext
    node_exts = _obj(kept.get("nodeExtensions"))
    for key, value in sorted(node_exts.items()):
        src = int(key) if key.isdigit() else -1
        if src not in nodes or not isinstance(value, dict):
            warn(f"{MEMBER}.nodeExtensions.{key}: node not exported; its extensions are dropped")
            continue
        for name, ext in sorted(value.items()):
            ext = copy.deepcopy(ext)
            if name == "VRMC_node_constraint" and isinstance(ext, dict) and \
                    not _constraint(ext, r, f"nodes[{key}].{name}"):
                continue
            out.node_extensions.setdefault(nodes[src], {})[name] = ext
    used = {n for n in _list(kept.get("extensionsUsed")) if isinstance(n, str)}
    used |= set(out.extensions) | {n for e in out.node_extensions.values() for n in e}
    out.extensions_used = sorted(used)
    return out
