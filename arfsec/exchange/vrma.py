"""VRM Animation (`.vrma`, `VRMC_vrm_animation` 1.0) -> a stored track of a VRM-based avatar.

A `.vrma` is a glTF whose nodes are a humanoid rig of its own (no mesh) and whose animation
moves them; `VRMC_vrm_animation.humanoid.humanBones` names each node's bone. It is motion
for *any* humanoid, so it becomes a track of an avatar through the humanoid map: the
avatar's nodes carry 23090-14 `mapping` paths (the importer writes them from VRM, E1), and
each path names a VRM bone.

Retargeting is the one VRM Animation defines (and three-vrm implements): a bone's animated
local rotation `a(t)` becomes a rotation in the rest-aligned world frame,
`q(t) = Wv_parent · a(t) · Wv_bone⁻¹` (`Wv`: the .vrma's rest world rotations), which is
applied to the avatar's bone the same way back, `r(t) = Wa_parent⁻¹ · q(t) · Wa_bone`, so
each bone turns in world space as in the animation whatever the two rest poses are. The hips
translation is taken in world space and scaled by the ratio of the two rest hip heights.

Each sample is evaluated with the importer's samplers (`arfsec.exchange.animation`) at
`rate` frames per second and at every key time; bones of the animation the avatar lacks, or
that are joints of none of its skeletons, are named in a warning. Expressions
(`VRMC_vrm_animation.expressions`) and look-at are not converted (named in a warning).

The track is stored with `arfsec.tracks.add_track` (strict: decoded against the package
first, the package rewritten atomically).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from arfsec.animate.transforms import compose_trs, hierarchy_order
from arfsec.codec.gltf import GltfAsset, load_gltf
from arfsec.errors import GltfError, LimitExceeded, UsageError
from arfsec.exchange.animation import (
    BODY_URN,
    Sampler,
    _frame_ticks,
    decompose,
    read_sampler,
)
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.model import Document
from arfsec.sample.skeleton import HUMANOID
from arfsec.stream import ConfigUnit, JointUnit, Unit, encode_stream, layout

__all__ = ["VrmaResult", "import_vrma", "vrma_stream"]

F64 = npt.NDArray[np.float64]
Warn = Callable[[str], None]
_BONE_OF_PATH = {j.path: j.name for j in HUMANOID}
_VRM0_THUMBS = {"leftThumbProximal", "leftThumbIntermediate", "rightThumbProximal", "rightThumbIntermediate"}


@dataclass
class VrmaResult:
    """The converted track: stream bytes and what it moves."""

    name: str
    stream: bytes
    timescale: float
    start: int
    end: int
    frames: int
    bones: list[str]
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "timescale": self.timescale, "start": self.start, "end": self.end,
                "frames": self.frames, "bones": list(self.bones), "warnings": list(self.warnings)}


# --- quaternions ([x, y, z, w], rows) -----------------------------------------------------------


def _qmul(a: F64, b: F64) -> F64:
    ax, ay, az, aw = np.moveaxis(np.broadcast_to(a, np.broadcast_shapes(a.shape, b.shape)), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.broadcast_to(b, np.broadcast_shapes(a.shape, b.shape)), -1, 0)
    out: F64 = np.stack([aw * bx + ax * bw + ay * bz - az * by,
                         aw * by - ax * bz + ay * bw + az * bx,
                         aw * bz + ax * by - ay * bx + az * bw,
                         aw * bw - ax * bx - ay * by - az * bz], axis=-1)
    return out


def _qinv(q: F64) -> F64:
    out: F64 = q * np.array([-1.0, -1.0, -1.0, 1.0])
    return out


def _rotation(m: F64) -> F64:
    """The rotation quaternion of an affine matrix (scale divided out)."""
    _t, q, _s, _e = decompose(m[None])
    out: F64 = q[0]
    return out


# --- node trees ---------------------------------------------------------------------------------


def _gltf_worlds(doc: dict[str, Any]) -> tuple[list[int], F64, F64]:
    """Parents, local and world rest matrices of a glTF document's nodes (row-major)."""
    nodes = doc.get("nodes") or []
    parent = [-1] * len(nodes)
    for i, nd in enumerate(nodes):
        for c in nd.get("children") or []:
            parent[c] = i
    local = np.empty((len(nodes), 4, 4))
    for i, nd in enumerate(nodes):
        if "matrix" in nd:
            local[i] = np.asarray(nd["matrix"], dtype=np.float64).reshape(4, 4).T
        else:
            r = nd.get("rotation")
            if r is not None:
                q = np.asarray(r, dtype=np.float64)
                r = q / max(float(np.linalg.norm(q)), 1e-12)
            local[i] = compose_trs(nd.get("translation"), r, nd.get("scale"))
    return parent, local, _worlds(parent, local)


def _worlds(parent: list[int], local: F64) -> F64:
    world = np.empty_like(local)
    for i in hierarchy_order(parent):  # parents first; no recursion on deep chains
        world[i] = local[i] if parent[i] < 0 else world[parent[i]] @ local[i]
    return world


def _avatar_tree(doc: Document) -> tuple[dict[int, int], list[int], F64, F64]:
    """ARF node id -> position, parents, local and world rest matrices of the avatar's nodes."""
    from arfsec.exchange.gltf_export import _node_local

    nodes = list(doc.components.nodes or [])
    pos = {n.id: i for i, n in enumerate(nodes)}
    by_id = {n.id: n for n in nodes}
    parent = [-1] * len(nodes)
    for i, n in enumerate(nodes):
        if n.parent is not None and n.parent in pos:
            parent[i] = pos[n.parent]
    for i, n in enumerate(nodes):
        for c in n.children or []:
            if c in pos and parent[pos[c]] < 0:
                parent[pos[c]] = i
    local = np.stack([_node_local(n, by_id) for n in nodes]) if nodes else np.zeros((0, 4, 4))
    return pos, parent, local, _worlds(parent, local)


# --- conversion ---------------------------------------------------------------------------------


def _vrma_bones(asset: GltfAsset, where: str) -> dict[str, int]:
    exts = asset.json.get("extensions")
    ext = exts.get("VRMC_vrm_animation") if isinstance(exts, dict) else None
    if not isinstance(ext, dict):
        raise GltfError(f"{where}: not a VRM Animation (no VRMC_vrm_animation extension)",
                        path="extensions.VRMC_vrm_animation")
    hum = ext.get("humanoid")
    bones = hum.get("humanBones") if isinstance(hum, dict) else None
    if not isinstance(bones, dict):
        raise GltfError(f"{where}: VRMC_vrm_animation.humanoid.humanBones is missing",
                        path="extensions.VRMC_vrm_animation.humanoid.humanBones")
    n = len(asset.json.get("nodes") or [])
    out: dict[str, int] = {}
    for bone, b in bones.items():
        node = b.get("node") if isinstance(b, dict) else None
        if isinstance(node, bool) or not isinstance(node, int) or not 0 <= node < n:
            raise GltfError(f"{where}: VRMC_vrm_animation.humanoid.humanBones.{bone}.node = {node!r} is not a "
                            f"node index below {n}", path=f"extensions.VRMC_vrm_animation.humanoid.humanBones.{bone}")
        out[str(bone)] = node
    return out


def vrma_stream(
    data: bytes,
    document: Document,
    *,
    name: str = "vrma",
    rate: float | None = 30.0,
    limits: Limits = DEFAULT_LIMITS,
    where: str | None = None,
    warn: Warn | None = None,
) -> VrmaResult:
    """Convert the first animation of a `.vrma` (its bytes) into an AAU stream for `document`.

    Raises:
        GltfError: not a VRM Animation, malformed samplers.
        UsageError: the avatar has no humanoid map, or no bone of the animation is a joint of it.
        LimitExceeded: too many frames.
    """
    warnings: list[str] = []

    def say(message: str) -> None:
        warnings.append(message)
        if warn is not None:
            warn(message)

    label = where or "the .vrma file"
    asset = load_gltf(data, limits=limits, where=where)
    bones = _vrma_bones(asset, label)
    anims = asset.json.get("animations") or []
    if not anims:
        raise GltfError(f"{label}: holds no animation", path="animations")
    if len(anims) > 1:
        say(f"{label}: {len(anims)} animations; the first is converted")
    ext = asset.json["extensions"]["VRMC_vrm_animation"]
    skipped = [k for k in ("expressions", "lookAt") if ext.get(k)]
    if skipped:
        say(f"{label}: VRMC_vrm_animation {' and '.join(skipped)} are not converted (only humanoid bones are)")
    v_parent, _v_local, v_world = _gltf_worlds(asset.json)
    pos, a_parent, a_local, a_world = _avatar_tree(document)
    nodes = list(document.components.nodes or [])
    avatar_bone: dict[str, int] = {}  # VRM bone -> avatar node position
    for i, n in enumerate(nodes):
        bone = _BONE_OF_PATH.get(n.mapping) if isinstance(n.mapping, str) else None
        if bone is not None:
            avatar_bone.setdefault(bone, i)
    if not avatar_bone:
        raise UsageError("the avatar has no humanoid map (no node has a 23090-14 mapping path); a .vrma needs a "
                         "VRM-based avatar")
    joint_of: dict[int, list[tuple[int, int]]] = {}
    for sk in document.components.skeletons or []:
        for j, node_id in enumerate(sk.joints):
            if node_id in pos:
                joint_of.setdefault(pos[node_id], []).append((sk.id, j))
    node_bone = {node: bone for bone, node in bones.items()}
    curves: dict[str, dict[str, Sampler]] = {}
    for c, ch in enumerate(anims[0].get("channels") or []):
        target = ch.get("target") or {}
        node, path = target.get("node"), target.get("path")
        bone = node_bone.get(node) if isinstance(node, int) else None
        if bone is None or path not in ("rotation", "translation") or (path == "translation" and bone != "hips"):
            say(f"{label}: animations[0].channels[{c}] ({path} of node {node}) is not a humanoid bone rotation or "
                "the hips translation; skipped")
            continue
        curves.setdefault(bone, {})[path] = read_sampler(asset, 0, ch["sampler"], path, 3 if path == "translation"
                                                         else 4)
    used: dict[str, tuple[int, list[tuple[int, int]]]] = {}
    for bone in sorted(curves):
        target = avatar_bone.get(bone)
        if target is None and bone in _VRM0_THUMBS:
            target = None
        if target is None:
            say(f"{label}: bone {bone!r} is not in the avatar's humanoid map; skipped")
            continue
        if target not in joint_of:
            say(f"{label}: bone {bone!r} (avatar node {nodes[target].id}) is a joint of no skeleton; skipped")
            continue
        used[bone] = (target, joint_of[target])
    if not used:
        raise UsageError(f"{label}: none of its animated bones is a skeleton joint of the avatar")
    all_times = np.concatenate([s.times for b in used for s in curves[b].values()])
    ticks, timescale = _frame_ticks(all_times, rate, limits, label)
    t = ticks.astype(np.float64) / timescale
    frames = len(ticks)
    per_skeleton: dict[int, dict[int, npt.NDArray[np.float64]]] = {}
    hips_ratio = 1.0
    if "hips" in bones and "hips" in avatar_bone:
        vh, ah = float(v_world[bones["hips"]][1, 3]), float(a_world[avatar_bone["hips"]][1, 3])
        if abs(vh) > 1e-6:
            hips_ratio = ah / vh
    for bone, (target, joints) in used.items():
        src = bones[bone]
        rest_t, rest_q, rest_s, _ = decompose(a_local[target][None])
        rot = np.broadcast_to(rest_q[0], (frames, 4))
        tra = np.broadcast_to(rest_t[0], (frames, 3))
        if "rotation" in curves[bone]:
            a = curves[bone]["rotation"].evaluate(t)
            wv_p = _rotation(v_world[v_parent[src]]) if v_parent[src] >= 0 else np.array([0.0, 0.0, 0.0, 1.0])
            wv_b = _rotation(v_world[src])
            wa_p = _rotation(a_world[a_parent[target]]) if a_parent[target] >= 0 else np.array([0.0, 0.0, 0.0, 1.0])
            wa_b = _rotation(a_world[target])
            q = _qmul(_qmul(wv_p, a), _qinv(wv_b))  # world-frame rotation from the rest pose
            rot = _qmul(_qmul(_qinv(wa_p), q), wa_b)
            rot = rot / np.linalg.norm(rot, axis=1, keepdims=True)
        if "translation" in curves[bone]:
            p = curves[bone]["translation"].evaluate(t)
            mv_p = v_world[v_parent[src]] if v_parent[src] >= 0 else np.eye(4)
            world = (p @ mv_p[:3, :3].T + mv_p[:3, 3]) * hips_ratio
            ma_p = a_world[a_parent[target]] if a_parent[target] >= 0 else np.eye(4)
            inv = np.linalg.inv(ma_p)
            tra = world @ inv[:3, :3].T + inv[:3, 3]
        mats = compose_trs(np.ascontiguousarray(tra), np.ascontiguousarray(rot),
                           np.broadcast_to(rest_s[0], (frames, 3)))
        for sid, j in joints:
            per_skeleton.setdefault(sid, {})[j] = mats.reshape(frames, 16)
    if frames * sum(len(v) for v in per_skeleton.values()) * 16 > limits.max_tensor_elements:
        raise LimitExceeded("max_tensor_elements", frames * sum(len(v) for v in per_skeleton.values()) * 16,
                            limits.max_tensor_elements, label)
    units: list[Unit] = [ConfigUnit(0, BODY_URN, timescale)]
    for sid in per_skeleton:
        if len(per_skeleton[sid]) > layout.MAX_COUNT or sid > layout.MAX_SET_ID:
            raise LimitExceeded("joints per AAU unit", len(per_skeleton[sid]), layout.MAX_COUNT, label)
    order = {sid: sorted(js) for sid, js in per_skeleton.items()}
    for f, tick in enumerate(ticks.tolist()):
        for sid, js in sorted(order.items()):
            units.append(JointUnit(tick, sid, js, np.stack([per_skeleton[sid][j][f] for j in js]).astype(np.float32)))
    return VrmaResult(name, encode_stream(units), timescale, int(ticks[0]), int(ticks[-1]), frames, sorted(used),
                      warnings)


def import_vrma(
    path: str | os.PathLike[str],
    package: str | os.PathLike[str],
    *,
    name: str | None = None,
    rate: float | None = 30.0,
    replace: bool = False,
    limits: Limits = DEFAULT_LIMITS,
) -> VrmaResult:
    """Convert `path` (.vrma) for the avatar in `package` and store it there as track `name`
    (default: the file's stem), with one sequence covering it.

    Raises:
        UsageError: a missing file, an avatar without a humanoid map, a track that exists.
        GltfError, LimitExceeded, StreamError: as `vrma_stream` and `arfsec.tracks.add_track`.
    """
    from arfsec.package import Package
    from arfsec.tracks import add_track

    p = Path(path)
    if not p.is_file():
        raise UsageError(f"{p} is not a file")
    size = p.stat().st_size
    if size > limits.max_glb_size:
        raise LimitExceeded("max_glb_size", size, limits.max_glb_size, str(p))
    track = name or "".join(ch if ch.isalnum() or ch in "_-" else "_" for ch in p.stem) or "vrma"
    with Package.open(package, limits=limits) as pkg:
        document = pkg.document
    result = vrma_stream(p.read_bytes(), document, name=track, rate=rate, limits=limits, where=p.name)
    add_track(package, track, result.stream, sequences=[(track, result.start, result.end)], replace=replace,
              mode="strict", limits=limits)
    return result
