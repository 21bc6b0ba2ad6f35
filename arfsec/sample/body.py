"""A skinned humanoid body: one tube per bone segment and an ellipsoid head.

Not art, but realistic in the ways that matter for testing and benchmarks: tens of
thousands of vertices, up to four influences blended across joints, a face region that
is a small fraction of the mesh (so sparse blendshape paths are exercised), and UVs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from arfsec.sample.skeleton import JointSpec, rest_globals

__all__ = ["HEAD_RADII", "Body", "build_body", "head_centre"]

#: Head ellipsoid radii (x, y, z) in metres, centred above the head joint.
HEAD_RADII = np.array([0.095, 0.115, 0.105])
_HEAD_OFFSET = np.array([0.0, 0.10, 0.01])
# Segments go from a joint to a preferred child: the palm spans hand -> middle finger.
_PELVIS_DROP = np.array([0.0, -0.09, 0.0])
_PREFERRED_CHILD = {"leftHand": "leftMiddleProximal", "rightHand": "rightMiddleProximal",
                    "upperChest": "neck", "hips": "spine"}


@dataclass
class Body:
    positions: npt.NDArray[np.float32]  # [V, 3]
    normals: npt.NDArray[np.float32]  # [V, 3]
    uvs: npt.NDArray[np.float32]  # [V, 2]
    indices: npt.NDArray[np.uint32]  # [T * 3]
    weights: npt.NDArray[np.float32]  # dense [V, J]
    head_vertices: npt.NDArray[np.int64]  # indices of the head ellipsoid's vertices


def head_centre(joints: list[JointSpec]) -> npt.NDArray[np.float64]:
    pos = rest_globals(joints)
    names = [j.name for j in joints]
    base = pos[names.index("head")] if "head" in names else pos[0]
    return np.asarray(base + _HEAD_OFFSET, dtype=np.float64)


def _grid_faces(rows: int, cols: int, base: int, wrap: bool) -> npt.NDArray[np.uint32]:
    """Two triangles per quad of a rows x cols vertex grid (wrapping around columns)."""
    c = cols if wrap else cols - 1
    r = np.arange(rows - 1)[:, None]
    k = np.arange(c)[None, :]
    a = base + r * cols + k
    b = base + r * cols + (k + 1) % cols
    cc = a + cols
    d = b + cols
    tri = np.stack([a, cc, b, b, cc, d], axis=-1).reshape(-1, 3)
    return tri.astype(np.uint32)


def _frame(axis: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    a = axis / np.linalg.norm(axis)
    helper = np.array([0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(a, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(a, u)


def _segments(joints: list[JointSpec]) -> list[tuple[int, int, float]]:
    names = {j.name: i for i, j in enumerate(joints)}
    out = []
    for i, j in enumerate(joints):
        if j.radius <= 0 or j.name == "head":
            continue
        children = [k for k, x in enumerate(joints) if x.parent == j.name]
        pref = _PREFERRED_CHILD.get(j.name)
        if pref in names:
            out.append((i, names[pref], j.radius))
        elif children:
            out.append((i, children[0], j.radius))
    return out


def _vertex_normals(pos: npt.NDArray[np.float64], tri: npt.NDArray[np.uint32]) -> npt.NDArray[np.float32]:
    face_n = np.cross(pos[tri[:, 1]] - pos[tri[:, 0]], pos[tri[:, 2]] - pos[tri[:, 0]])
    n = np.zeros_like(pos)
    for c in range(3):
        for k in range(3):
            n[:, c] += np.bincount(tri[:, k], weights=face_n[:, c], minlength=len(pos))
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return (n / np.where(length == 0, 1.0, length)).astype(np.float32)


def build_body(joints: list[JointSpec], vertices: int, influences: int = 4) -> Body:
    """A body of about `vertices` vertices skinned to `joints` (dense [V, J] weights)."""
    if vertices < 200:
        raise ValueError("a sample body needs at least 200 vertices")
    rest = rest_globals(joints)
    parent = [next((k for k, x in enumerate(joints) if x.name == j.parent), -1) for j in joints]
    segs = _segments(joints)
    names = [j.name for j in joints]
    has_head = "head" in names
    # Budget: the head takes 1/6 of the vertices; segments share the rest by surface area.
    head_budget = vertices // 6 if has_head else 0
    ring_sides = [int(np.clip(round(r * 500), 8, 48)) for _, _, r in segs]
    lengths = [float(np.linalg.norm(rest[b] - rest[a])) for a, b, _ in segs]
    area = np.array([L * s for L, s in zip(lengths, ring_sides, strict=True)])
    rest_budget = vertices - head_budget
    rings = np.maximum(2, np.round(rest_budget * area / area.sum() / np.array(ring_sides))).astype(int)

    pos_parts, uv_parts, tri_parts, w_rows = [], [], [], []
    count = 0
    J = len(joints)
    for (a, b, radius), sides, n_rings in zip(segs, ring_sides, rings, strict=True):
        start = rest[a] + (_PELVIS_DROP if parent[a] < 0 else 0.0)  # the pelvis reaches down to the legs
        axis = rest[b] - start
        u, v = _frame(axis)
        t = np.linspace(0.0, 1.0, n_rings)
        ang = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
        taper = 1.0 - 0.15 * t
        ring = np.cos(ang)[None, :, None] * u + np.sin(ang)[None, :, None] * v
        p = start + t[:, None, None] * axis + radius * taper[:, None, None] * ring
        pos_parts.append(p.reshape(-1, 3))
        uv = np.stack(np.broadcast_arrays(ang[None, :] / (2 * np.pi), t[:, None]), axis=-1)
        uv_parts.append(uv.reshape(-1, 2))
        tri_parts.append(_grid_faces(n_rings, sides, count, wrap=True))
        # Weights along the segment: blend with the parent near the start, the child near the end.
        w = np.zeros((n_rings, J))
        w_parent = np.clip(0.5 - t / 0.4, 0.0, 0.5) if parent[a] >= 0 else np.zeros_like(t)
        w_child = np.clip((t - 0.8) / 0.4, 0.0, 0.5)
        w[:, a] = 1.0 - w_parent - w_child
        if parent[a] >= 0:
            w[:, parent[a]] += w_parent
        w[:, b] += w_child
        w_rows.append(np.repeat(w, sides, axis=0))
        count += n_rings * sides

    head_idx = np.zeros(0, dtype=np.int64)
    if has_head:
        h = names.index("head")
        lat_n = max(8, int(np.sqrt(head_budget / 2)))
        lon_n = max(8, head_budget // lat_n)
        lat = np.linspace(-np.pi / 2 * 0.96, np.pi / 2 * 0.96, lat_n)
        lon = np.linspace(0.0, 2 * np.pi, lon_n, endpoint=False)
        unit = np.stack([np.cos(lat)[:, None] * np.sin(lon)[None, :],
                         np.broadcast_to(np.sin(lat)[:, None], (lat_n, lon_n)),
                         np.cos(lat)[:, None] * np.cos(lon)[None, :]], axis=-1).reshape(-1, 3)
        centre = head_centre(joints)
        p = centre + unit * HEAD_RADII
        pos_parts.append(p)
        uv_parts.append(np.stack(np.broadcast_arrays(lon[None, :] / (2 * np.pi),
                                                     (lat[:, None] / np.pi) + 0.5), axis=-1).reshape(-1, 2))
        tri_parts.append(_grid_faces(lat_n, lon_n, count, wrap=True))
        w = np.zeros((len(p), J))
        y, z = unit[:, 1], unit[:, 2]
        w_jaw = np.clip((-y - 0.25) / 0.3, 0.0, 1.0) * np.clip(z / 0.3, 0.0, 1.0) * 0.8
        w_neck = np.clip((-y - 0.75) / 0.2, 0.0, 0.5)
        if "jaw" in names:
            w[:, names.index("jaw")] = w_jaw
        else:
            w_jaw = np.zeros_like(w_jaw)
        if "neck" in names:
            w[:, names.index("neck")] = w_neck
        else:
            w_neck = np.zeros_like(w_neck)
        w[:, h] = 1.0 - w_jaw - w_neck
        w_rows.append(w)
        head_idx = np.arange(count, count + len(p))
        count += len(p)

    positions = np.concatenate(pos_parts)
    tri = np.concatenate(tri_parts)
    weights = np.concatenate(w_rows)
    weights = _top_k(weights, influences)
    return Body(
        positions=positions.astype(np.float32),
        normals=_vertex_normals(positions, tri),
        uvs=np.concatenate(uv_parts).astype(np.float32),
        indices=tri.reshape(-1).astype(np.uint32),
        weights=weights.astype(np.float32),
        head_vertices=head_idx,
    )


def _top_k(w: npt.NDArray[np.float64], k: int) -> npt.NDArray[np.float64]:
    if w.shape[1] > k:
        cut = np.partition(w, -k, axis=1)[:, -k][:, None]
        w = np.where(w >= cut, w, 0.0)
    s = w.sum(axis=1, keepdims=True)
    return w / np.where(s == 0, 1.0, s)
