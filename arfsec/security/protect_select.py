"""Which data items a protection selector names (`arf protect PKG SELECTOR`).

A selector is resolved exactly as the loader resolves references, so "protect `mesh:0`"
closes what loading that mesh reads and nothing else. Deny by default: a term that names
nothing is a `UsageError`, never a silent no-op (a typo must not leave an item in the clear).
The checks on what may be protected at all (entry ownership, already protected) are in
`package_protect`.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

from arfsec.errors import UsageError
from arfsec.model import DataItem, Document, DocumentIndex, Lod, LodSelection
from arfsec.model.index import IdMap

__all__ = ["COMPONENT_KINDS", "select_items"]

#: Selector prefixes naming components by id (`mesh:0`), each mapped to the LOD member that lists them.
COMPONENT_KINDS = {
    "mesh": "meshes", "skin": "skins", "skeleton": "skeletons", "blendshapeSet": "blendshapeSets",
    "landmarkSet": "landmarkSets", "textureSet": "textureSets",
}


def _glob_regex(pattern: str) -> re.Pattern[str]:
    """Shell-style glob over uris: `*` and `?` stay inside one path segment, `**` crosses them."""
    out, i = [], 0
    while i < len(pattern):
        c = pattern[i]
        if pattern.startswith("**", i):
            out.append(".*")
            i += 2
            continue
        if c == "*":
            out.append("[^/]*")
        elif c == "?":
            out.append("[^/]")
        elif c == "[":
            j = pattern.find("]", i + 2 if pattern[i + 1 : i + 2] in ("!", "]") else i + 1)
            if j < 0:
                out.append(re.escape(c))
            else:
                body = pattern[i + 1 : j]
                body = "^" + body[1:] if body.startswith("!") else body
                out.append(f"[{body.replace(chr(92), chr(92) * 2)}]")
                i = j
        else:
            out.append(re.escape(c))
        i += 1
    return re.compile("".join(out) + r"\Z")


def _component_items(ix: DocumentIndex, kind: str, cid: int) -> list[DataItem]:
    """The data items of one component, resolved exactly as the loader resolves them."""
    collections: dict[str, IdMap[Any]] = {
        "mesh": ix.meshes, "skin": ix.skins, "skeleton": ix.skeletons, "blendshapeSet": ix.blendshape_sets,
        "landmarkSet": ix.landmark_sets, "textureSet": ix.texture_sets}
    collection = collections[kind]
    if cid not in collection:
        have = ", ".join(str(i) for i in collection.items) or "none"
        raise UsageError(f"selector {kind}:{cid}: no {kind} with id {cid} (ids: {have})")
    asset = ix.doc.structure.assets[0]
    probe = Lod(name=f"{kind}:{cid}", **{COMPONENT_KINDS[kind]: [cid]})
    items = ix.lod_data_items(LodSelection(asset, probe, 0, 0))
    if kind == "textureSet":
        # A texture set's `material` usually points into the mesh's own GLB: protecting the
        # textures must not close the geometry as a side effect (name the mesh for that).
        geometry = {id(d) for m in ix.doc.components.meshes or [] for d in _component_items(ix, "mesh", m.id)}
        items = [d for d in items if id(d) not in geometry]
    return items


def _lod_exclusive_items(ix: DocumentIndex, name: str) -> list[DataItem]:
    """Items of every LOD named `name` that no other LOD of the same asset uses."""
    found = False
    out: list[DataItem] = []
    for asset in ix.doc.structure.assets:
        for li, lod in enumerate(asset.lods):
            if lod.name != name:
                continue
            found = True
            mine = ix.lod_data_items(ix.select(asset.id, li))
            others = {id(d) for lj in range(len(asset.lods)) if lj != li
                      for d in ix.lod_data_items(ix.select(asset.id, lj))}
            out.extend(d for d in mine if id(d) not in others)
    if not found:
        names = sorted({lod.name for a in ix.doc.structure.assets for lod in a.lods})
        raise UsageError(f"selector lod:{name}: no LOD of that name (LODs: {', '.join(names)})")
    if not out:
        raise UsageError(f"selector lod:{name}: every item of that LOD is also used by another LOD of its "
                         "asset; protecting them would close the other LOD too (name the items instead)")
    return out


def select_items(document: Document, selector: str | Sequence[str]) -> list[DataItem]:
    """The data items a selector names, in document order, each once.

    A selector is one or more comma-separated terms (or a sequence of them); the result is
    their union. Each term is:

    - a data item id: `12`;
    - a component: `mesh:0`, `skin:0`, `skeleton:0`, `blendshapeSet:0`, `landmarkSet:0`,
      `textureSet:0` (by component id): every data item that component references, resolved
      as the loader resolves it (a mesh's GLB and extra data, a skin's weights, a skeleton's
      inverse bind matrices, a set's shapes, landmark tensors, a texture set's images and its
      material item unless that is a mesh's geometry);
    - a LOD: `lod:high_quality`: the items of that LOD that no *other* LOD of the same asset
      uses, so a shared skeleton and a public low LOD stay readable;
    - otherwise a glob over data uris: `meshes/*.glb` (`*`, `?` and `[...]` stay inside one
      path segment, `**` crosses segments).

    Raises:
        UsageError: an empty selector, or a term that names nothing (deny by default: a typo
            must not protect nothing, or the wrong thing, silently).
    """
    terms = [t.strip() for part in ([selector] if isinstance(selector, str) else selector) for t in part.split(",")]
    terms = [t for t in terms if t]
    if not terms:
        raise UsageError("empty selector: name items by id, uri glob, component (mesh:0) or LOD (lod:NAME)")
    ix = DocumentIndex(document)
    chosen: set[int] = set()
    for term in terms:
        kind, sep, rest = term.partition(":")
        if term.isdigit():
            item = ix.data_item(int(term))
            if item is None:
                raise UsageError(f"selector {term}: no data item with id {term}")
            hits = [item]
        elif sep and kind == "lod":
            hits = _lod_exclusive_items(ix, rest)
        elif sep and kind in COMPONENT_KINDS:
            if not rest.isdigit():
                raise UsageError(f"selector {term}: {kind}: takes a component id, e.g. {kind}:0")
            hits = _component_items(ix, kind, int(rest))
            if not hits:
                raise UsageError(f"selector {term}: that {kind} references no data item")
        else:
            rx = _glob_regex(term)
            hits = [d for d in document.data if rx.match(d.uri)]
            if not hits:
                raise UsageError(f"selector {term}: matches no data uri")
        chosen.update(id(d) for d in hits)
    return [d for d in document.data if id(d) in chosen]
