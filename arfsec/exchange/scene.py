"""An ARF avatar in a glTF scene: MPEG-I Scene Description's `MPEG_node_avatar` extension
(ISO/IEC 23090-14 2nd edition; docs/format-decisions.md SD1-SD6).

`export_scene`, in order:
1. the chosen asset/LOD as glTF (`export_gltf`: meshes, skin, morph targets, stored tracks as
   animations);
2. a new node, the avatar node (named after the avatar), becomes the scene's only root, with
   the exported roots (the skeleton and the mesh nodes) as its children;
3. its `MPEG_node_avatar` extension: `type` is `ARF_AVATAR_TYPE`; `mappings` pairs each
   skeleton node whose ARF `mapping` is an avatar path (`/full_body/...`, what `arf import`
   writes from a VRM humanoid map) with that path, keeping the largest set in which every
   mapped node's nearest mapped ancestor has a path that is a proper prefix of its own (the
   extension's rule; the nodes left out are named in a warning); `extras.arf` references the
   package (its URI relative to the scene, size and SHA-256), the asset, the LOD and the stored
   streams with their sequences;
4. `extensionsUsed` names the extension (not `extensionsRequired`: a viewer without it still
   shows the meshes); written as `.glb`, or as `.gltf` with its buffer in `NAME.bin` beside it.

`load_scene`, in order: the scene is parsed by the hardened glTF reader (an external buffer is
read only from the scene's own directory); exactly one node carries `MPEG_node_avatar` with our
type (`SceneError` otherwise: none, several, another type); its mappings name existing nodes
and avatar paths; the package URI is a relative path inside the scene's directory (no scheme,
no absolute path, no `..`: `SceneError`); the file's size and SHA-256 equal the reference's
(`SizeMismatch`, `HashMismatch`) before it is opened; then `Avatar.load` of that asset and LOD.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any
from urllib.parse import unquote

from arfsec._internal.atomic import atomic_write
from arfsec.avatar import Avatar
from arfsec.codec.glb_writer import assemble_glb
from arfsec.codec.gltf import load_gltf
from arfsec.errors import HashMismatch, SceneError, SizeMismatch, UsageError
from arfsec.exchange.gltf_export import export_gltf
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.package import Package

__all__ = ["ARF_AVATAR_TYPE", "EXTENSION", "SceneAvatar", "SceneExport", "export_scene", "load_scene"]

EXTENSION = "MPEG_node_avatar"
#: `MPEG_node_avatar.type` of an ARF avatar (format decision SD1).
ARF_AVATAR_TYPE = "urn:mpeg:mpegI:23090-39:arf"
_ROOT = "/full_body"
_HASH_CHUNK = 1 << 20


@dataclass
class SceneExport:
    output: Path
    size: int
    node: int
    mappings: list[dict[str, Any]]
    streams: list[dict[str, Any]]
    warnings: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        return {"output": str(self.output), "size": self.size, "avatarNode": self.node,
                "mappings": len(self.mappings), "streams": [s["uri"] for s in self.streams],
                "warnings": list(self.warnings)}


@dataclass
class SceneAvatar:
    """The avatar a scene places: its node, mappings and references, and the loaded avatar."""

    avatar: Avatar
    package: Path
    node: int
    node_name: str | None
    mappings: list[tuple[str, int]]
    asset: str | int | None
    lod: str | int | None
    streams: list[dict[str, Any]]

    def summary(self) -> dict[str, Any]:
        sel = self.avatar.selection
        return {"package": str(self.package), "avatarNode": self.node, "nodeName": self.node_name,
                "mappings": [{"path": p, "node": n} for p, n in self.mappings],
                "asset": sel.asset.name, "lod": sel.lod.name, "meshes": len(self.avatar.meshes),
                "streams": self.streams}


# --- export ----------------------------------------------------------------------------------


def export_scene(package: str | os.PathLike[str], output: str | os.PathLike[str], *,
                 asset: str | int | None = None, lod: str | int | None = None,
                 limits: Limits = DEFAULT_LIMITS) -> SceneExport:
    """Write a glTF scene (`.glb` or `.gltf`) placing the package's avatar; see the module docstring.

    Raises:
        UsageError: `output` is neither .glb nor .gltf.
        ArfError: the package cannot be loaded or exported (`export_gltf`'s errors).
    """
    from arfsec.tracks import list_tracks

    src, out = Path(package), Path(output)
    kind = out.suffix.lower()
    if kind not in (".glb", ".gltf"):
        raise UsageError(f"a scene is written as .glb or .gltf, not {out.name!r}")
    here = out.resolve().parent
    if not src.resolve().is_relative_to(here):
        raise UsageError(f"write the scene in the package's directory or above it: a scene references its "
                         f"package by a relative path that stays inside the scene's directory ({src})")
    rel = src.resolve().relative_to(here).as_posix()
    size, digest = _file_digest(src)
    with Package.open(src, limits=limits) as pkg:
        exported = export_gltf(pkg, asset=asset, lod=lod, limits=limits)
        nodes = {n.id: n for n in pkg.document.components.nodes or []}
        streams = [t.to_dict() for t in list_tracks(pkg, limits=limits).tracks if not t.protected]
    warnings = list(exported.warnings)
    gltf = load_gltf(exported.glb, limits=limits)
    doc, binary = gltf.json, bytes(gltf.buffers[0]) if gltf.buffers else b""
    gltf_nodes: list[dict[str, Any]] = doc.setdefault("nodes", [])
    scene = doc["scenes"][doc.get("scene", 0)]
    paths = {i: str(nodes[i].mapping) for i in range(len(gltf_nodes))
             if i in nodes and gltf_nodes[i].get("name") == nodes[i].name and _is_path(nodes[i].mapping)}
    parent = {c: i for i, n in enumerate(gltf_nodes) for c in n.get("children", [])}
    kept = consistent_mappings(paths, parent)
    dropped = sorted(set(paths) - kept)
    if dropped:
        warnings.append(f"{len(dropped)} avatar paths left out of {EXTENSION}.mappings (an ancestor's path is "
                        "not a prefix of theirs): " + ", ".join(f"{gltf_nodes[i].get('name')}={paths[i]}"
                                                                for i in dropped[:8]))
    sel = exported.selection
    assert sel is not None
    mappings = [{"path": paths[i], "node": i} for i in sorted(kept, key=lambda i: (paths[i], i))]
    avatar_node = len(gltf_nodes)
    gltf_nodes.append({
        "name": _avatar_name(doc) or sel.asset.name,
        "children": list(scene["nodes"]),
        "extensions": {EXTENSION: {"type": ARF_AVATAR_TYPE, "mappings": mappings, "extras": {"arf": {
            "package": {"uri": rel, "size": size, "sha256": digest},
            "asset": sel.asset.id, "lod": sel.lod.name, "streams": streams}}}},
    })
    scene["nodes"] = [avatar_node]
    doc["extensionsUsed"] = sorted({*doc.get("extensionsUsed", []), EXTENSION})
    data = _write(doc, binary, out, kind)
    return SceneExport(out, data, avatar_node, mappings, streams, warnings)


def consistent_mappings(paths: dict[int, str], parent: dict[int, int]) -> set[int]:
    """The largest set of mapped nodes in which each node's nearest kept ancestor has a path
    that is a proper prefix of its own (`MPEG_node_avatar`'s rule for mappings).

    A tree dynamic programme: for a node and the path its nearest kept ancestor imposes,
    either drop it (its subtrees keep the same constraint) or keep it (they take its path).
    Its work is nodes x mapped ancestors; past `_DP_BUDGET` (a hostile node tree) the greedy
    top-down choice is taken instead (keep a node when its nearest kept ancestor allows it),
    which is linear."""
    children: dict[int, list[int]] = {}
    for c, p in parent.items():
        children.setdefault(p, []).append(c)
    nodes = set(paths) | set(parent) | set(parent.values())
    roots = sorted(n for n in nodes if n not in parent)
    # top-down order, and for each node the paths its mapped ancestors may impose
    imposed: dict[int, tuple[str, ...]] = {r: ("",) for r in roots}
    order, stack, work = [], list(roots), 0
    while stack:
        n = stack.pop()
        order.append(n)
        below = imposed[n] + ((paths[n],) if n in paths else ())
        work += len(below)
        if work > _DP_BUDGET:
            return _greedy(paths, children, roots)
        for c in children.get(n, []):
            imposed[c] = below
            stack.append(c)
    best: dict[tuple[int, str], int] = {}
    for n in reversed(order):
        path, kids = paths.get(n), children.get(n, [])
        for prefix in imposed[n]:
            drop = sum(best[(c, prefix)] for c in kids)
            keep = 1 + sum(best[(c, path)] for c in kids) if path is not None and _allowed(path, prefix) else -1
            best[(n, prefix)] = max(drop, keep)
    kept: set[int] = set()
    todo = [(r, "") for r in roots]
    while todo:
        n, prefix = todo.pop()
        path, kids = paths.get(n), children.get(n, [])
        if path is not None and _allowed(path, prefix) and \
                1 + sum(best[(c, path)] for c in kids) > sum(best[(c, prefix)] for c in kids):
            kept.add(n)
            prefix = path
        todo.extend((c, prefix) for c in kids)
    return kept


_DP_BUDGET = 2_000_000  # (node, imposed path) pairs the programme may visit


def _allowed(path: str, prefix: str) -> bool:
    return not prefix or path.startswith(prefix + "/")


def _greedy(paths: dict[int, str], children: dict[int, list[int]], roots: list[int]) -> set[int]:
    kept: set[int] = set()
    todo = [(r, "") for r in roots]
    while todo:
        n, prefix = todo.pop()
        path = paths.get(n)
        if path is not None and _allowed(path, prefix):
            kept.add(n)
            prefix = path
        todo.extend((c, prefix) for c in children.get(n, []))
    return kept


def _is_path(mapping: object) -> bool:
    return isinstance(mapping, str) and (mapping == _ROOT or mapping.startswith(_ROOT + "/")) and "//" not in mapping


def _avatar_name(doc: dict[str, Any]) -> str | None:
    md = doc.get("extras", {}).get("arf", {}).get("metadata", {})
    name = md.get("name") if isinstance(md, dict) else None
    return name if isinstance(name, str) and name else None


def _write(doc: dict[str, Any], binary: bytes, out: Path, kind: str) -> int:
    if kind == ".gltf":
        bin_path = out.with_suffix(".bin")
        if doc.get("buffers"):
            doc["buffers"][0]["uri"] = bin_path.name
        with atomic_write(bin_path, mode=0o644) as f:
            f.write(binary)
        text = json.dumps(doc, indent=1, ensure_ascii=False, allow_nan=False).encode("utf-8") + b"\n"
        with atomic_write(out, mode=0o644) as f:
            f.write(text)
        return len(text) + len(binary)
    glb = assemble_glb(doc, binary or None)
    with atomic_write(out, mode=0o644) as f:
        f.write(glb)
    return len(glb)


def _file_digest(path: Path) -> tuple[int, str]:
    h, size = hashlib.sha256(), 0
    try:
        with path.open("rb", buffering=0) as f:
            while chunk := f.read(_HASH_CHUNK):
                h.update(chunk)
                size += len(chunk)
    except FileNotFoundError:
        raise UsageError(f"{path} does not exist") from None
    except IsADirectoryError:
        raise UsageError(f"{path} is a directory, not a package") from None
    return size, h.hexdigest()


# --- import ----------------------------------------------------------------------------------


def load_scene(scene: str | os.PathLike[str], *, node: int | None = None, limits: Limits = DEFAULT_LIMITS,
               load: Callable[..., Avatar] | None = None) -> SceneAvatar:
    """Find the ARF avatar a scene places and load it; see the module docstring for the checks.

    Args:
        node: the avatar node's index, when the scene places several avatars.
        load: how to load the package (default `Avatar.load`; `arf scene import --trust` passes
            a verified load).

    Raises:
        SceneError: no (or several) ARF avatar nodes, malformed mappings or references.
        SizeMismatch, HashMismatch: the package is not the one the scene references.
        GltfError, LimitExceeded: the scene itself is malformed.
    """
    path = Path(scene)
    base = path.resolve().parent
    try:
        if path.stat().st_size > limits.max_glb_size:
            raise SceneError(f"the scene is over max_glb_size ({limits.max_glb_size} bytes)")
        data = path.read_bytes()
    except FileNotFoundError:
        raise UsageError(f"{path} does not exist") from None
    gltf = load_gltf(data, resolve_uri=lambda uri: _read_buffer(base, uri, limits), limits=limits, where=path.name)
    doc = gltf.json
    gltf_nodes = doc.get("nodes", [])
    found = [i for i, n in enumerate(gltf_nodes) if isinstance(n.get("extensions"), dict)
             and isinstance(n["extensions"].get(EXTENSION), dict)]
    ours = [i for i in found if gltf_nodes[i]["extensions"][EXTENSION].get("type") == ARF_AVATAR_TYPE]
    if node is not None:
        if node not in ours:
            raise SceneError(f"node {node} carries no {EXTENSION} of type {ARF_AVATAR_TYPE}", node=node)
        ours = [node]
    if not ours:
        other = sorted({str(gltf_nodes[i]["extensions"][EXTENSION].get("type")) for i in found})
        raise SceneError(f"no node of the scene carries {EXTENSION} with type {ARF_AVATAR_TYPE}"
                         + (f" (found types: {', '.join(other)})" if other else ""))
    if len(ours) > 1:
        raise SceneError(f"the scene places {len(ours)} ARF avatars (nodes {ours}); choose one with --node")
    at = ours[0]
    ext = gltf_nodes[at]["extensions"][EXTENSION]
    mappings = _mappings(ext.get("mappings"), len(gltf_nodes), at)
    ref = ext.get("extras", {}).get("arf") if isinstance(ext.get("extras"), dict) else None
    if not isinstance(ref, dict) or not isinstance(ref.get("package"), dict):
        raise SceneError(f"node {at}: {EXTENSION}.extras.arf.package is missing", node=at)
    pkg_ref = ref["package"]
    uri, size, digest = pkg_ref.get("uri"), pkg_ref.get("size"), pkg_ref.get("sha256")
    if not isinstance(uri, str) or not isinstance(size, int) or not isinstance(digest, str):
        raise SceneError(f"node {at}: the package reference needs uri, size and sha256", node=at)
    target = _sibling(base, uri, limits)
    actual_size, actual = _file_digest(target)
    if actual_size != size:
        raise SizeMismatch("the package is not the one the scene references", entry=uri, expected=size,
                           actual=actual_size)
    if not hmac.compare_digest(actual, digest.lower()):
        raise HashMismatch("the package's SHA-256 is not the one the scene references", entry=uri)
    asset, lod = ref.get("asset"), ref.get("lod")
    asset = asset if isinstance(asset, str | int) and not isinstance(asset, bool) else None
    lod = lod if isinstance(lod, str | int) and not isinstance(lod, bool) else None
    avatar = (load or Avatar.load)(target, asset=asset, lod=lod, limits=limits)
    streams = [s for s in ref.get("streams", []) if isinstance(s, dict)] if isinstance(ref.get("streams"), list) \
        else []
    name = gltf_nodes[at].get("name")
    return SceneAvatar(avatar, target, at, name if isinstance(name, str) else None, mappings, asset, lod,
                       streams[:limits.max_collection_items])


def _mappings(raw: object, n_nodes: int, at: int) -> list[tuple[str, int]]:
    if not isinstance(raw, list):
        raise SceneError(f"node {at}: {EXTENSION}.mappings must be an array", node=at)
    out = []
    for k, m in enumerate(raw):
        if not isinstance(m, dict) or not isinstance(m.get("path"), str) or not isinstance(m.get("node"), int) \
                or isinstance(m.get("node"), bool):
            raise SceneError(f"node {at}: {EXTENSION}.mappings[{k}] needs a path and a node index", node=at)
        if not 0 <= m["node"] < n_nodes:
            raise SceneError(f"node {at}: {EXTENSION}.mappings[{k}].node {m['node']} is not a node of the scene",
                             node=at)
        if not _is_path(m["path"]):
            raise SceneError(f"node {at}: {EXTENSION}.mappings[{k}].path {m['path'][:80]!r} is not an avatar path "
                             f"({_ROOT}/...)", node=at)
        out.append((m["path"], m["node"]))
    return out


def _read_buffer(base: Path, uri: str, limits: Limits) -> bytes:
    target = _sibling(base, uri, limits)
    try:
        if target.stat().st_size > limits.max_glb_size:
            raise SceneError(f"the buffer {uri[:80]!r} is over max_glb_size ({limits.max_glb_size} bytes)")
        return target.read_bytes()
    except FileNotFoundError:
        raise SceneError(f"the buffer {uri[:80]!r} is not beside the scene") from None


def _sibling(base: Path, uri: str, limits: Limits) -> Path:
    """A URI of the scene as a file in its directory (or below): relative, no scheme, no `..`
    (checked after percent-decoding, so `%2e%2e` is `..`)."""
    uri = unquote(uri)
    if len(uri) > limits.max_name_length or "\\" in uri or "\x00" in uri or ":" in uri or uri.startswith("/"):
        raise SceneError(f"the reference {uri[:80]!r} is not a relative path inside the scene's directory")
    parts = PurePosixPath(uri).parts
    if not parts or any(p in ("..", ".") for p in parts):
        raise SceneError(f"the reference {uri[:80]!r} leaves the scene's directory")
    target = base.joinpath(*parts)
    if not target.resolve().is_relative_to(base):  # a symbolic link out of the directory
        raise SceneError(f"the reference {uri[:80]!r} resolves outside the scene's directory")
    return target
