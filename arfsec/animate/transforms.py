"""Rigid transforms as row-major 4x4 matrices (ARF.md section 1 and 8).

ARF stores matrices row-major with the translation in column 3, so numpy arrays of shape
[..., 4, 4] here are used as `M @ v` with column vectors. Quaternions are [x, y, z, w].
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

__all__ = [
    "compose_trs",
    "global_transforms",
    "hierarchy_order",
    "quat_to_matrix",
]


def quat_to_matrix(q: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Rotation matrices [..., 3, 3] from quaternions [..., 4] ([x, y, z, w]); normalises."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    q = q / np.where(n == 0, 1.0, n)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty((*q.shape[:-1], 3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - z * w)
    out[..., 0, 2] = 2 * (x * z + y * w)
    out[..., 1, 0] = 2 * (x * y + z * w)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - x * w)
    out[..., 2, 0] = 2 * (x * z - y * w)
    out[..., 2, 1] = 2 * (y * z + x * w)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def compose_trs(
    translation: npt.ArrayLike | None = None,
    rotation: npt.ArrayLike | None = None,
    scale: npt.ArrayLike | None = None,
) -> npt.NDArray[np.float64]:
    """L = T . R . S (glTF semantics), as one row-major 4x4 matrix or a batch [..., 4, 4]."""
    t = np.zeros(3) if translation is None else np.asarray(translation, dtype=np.float64)
    r = np.array([0.0, 0.0, 0.0, 1.0]) if rotation is None else np.asarray(rotation, dtype=np.float64)
    s = np.ones(3) if scale is None else np.asarray(scale, dtype=np.float64)
    batch = np.broadcast_shapes(t.shape[:-1], r.shape[:-1], s.shape[:-1])
    m = np.zeros((*batch, 4, 4))
    m[..., :3, :3] = quat_to_matrix(r) * s[..., None, :]
    m[..., :3, 3] = t
    m[..., 3, 3] = 1.0
    return m


def hierarchy_order(parents: Sequence[int]) -> list[int]:
    """Indices ordered so every parent comes before its children; `-1` marks a root.

    Raises ValueError on a cycle or a parent index out of range (the document checks
    report those with a JSON path before anything gets here).
    """
    n = len(parents)
    children: list[list[int]] = [[] for _ in range(n)]
    roots: list[int] = []
    for i, p in enumerate(parents):
        if p < 0:
            roots.append(i)
        elif p >= n:
            raise ValueError(f"parent index {p} of joint {i} is out of range")
        else:
            children[p].append(i)
    order: list[int] = []
    stack = list(reversed(roots))
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(reversed(children[i]))
    if len(order) != n:
        raise ValueError("the hierarchy has a cycle")
    return order


def global_transforms(
    local: npt.NDArray[np.floating],
    parents: Sequence[int],
    order: Sequence[int] | None = None,
    out: npt.NDArray[np.floating] | None = None,
) -> npt.NDArray[np.floating]:
    """G_j = G_parent(j) . L_j for local matrices [J, 4, 4], evaluated in hierarchy order."""
    order = hierarchy_order(parents) if order is None else order
    g = np.empty_like(local) if out is None else out
    for j in order:
        p = parents[j]
        if p < 0:
            g[j] = local[j]
        else:
            np.matmul(g[p], local[j], out=g[j])
    return g
