"""Skeleton pose: local transforms -> global transforms -> skin matrices (ARF.md section 8).

`G_j = G_parent(j) . pre_j . L_j` and `S_j = G_j . IBM_j`. Joints are grouped by depth so
one batched matmul per level replaces a Python loop per joint (47 us instead of 116 us
for 100 joints, PERF.md section 3). Every buffer is allocated once and reused per frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from arfsec.animate.transforms import hierarchy_order

__all__ = ["PoseSolver"]

F64 = npt.NDArray[np.float64]


class PoseSolver:
    """Evaluates one skeleton's pose; holds the current local transforms between frames.

    Joints absent from a sample keep their last pose (rest pose before any sample): the
    caller only overwrites the rows it received (ARF.md section 8; libarf resets them to
    identity instead, which docs/format-decisions.md records).
    """

    def __init__(
        self,
        parents: Sequence[int],
        rest_local: F64,
        pre: F64 | None = None,
        inverse_bind: F64 | None = None,
    ) -> None:
        J = len(parents)
        if rest_local.shape != (J, 4, 4):
            raise ValueError(f"rest_local must be [{J}, 4, 4], not {list(rest_local.shape)}")
        self.parents = np.asarray(parents, dtype=np.intp)
        order = hierarchy_order(list(parents))
        depth = np.zeros(J, dtype=np.intp)
        for j in order:
            p = parents[j]
            depth[j] = 0 if p < 0 else depth[p] + 1
        self.levels = [np.flatnonzero(depth == d) for d in range(int(depth.max()) + 1 if J else 0)]
        self.rest_local = np.array(rest_local, dtype=np.float64)
        self.pre = np.broadcast_to(np.eye(4), (J, 4, 4)).copy() if pre is None else np.array(pre, dtype=np.float64)
        self.has_pre = not np.allclose(self.pre, np.eye(4))
        self.inverse_bind = (np.broadcast_to(np.eye(4), (J, 4, 4)).copy() if inverse_bind is None
                             else np.array(inverse_bind, dtype=np.float64))
        self.local = self.rest_local.copy()
        self._eff = np.empty_like(self.local)
        self.globals = np.empty_like(self.local)
        self.skin = np.empty((J, 4, 4), dtype=np.float64)
        self.skin32 = np.empty((J, 12), dtype=np.float32)

    @property
    def joint_count(self) -> int:
        return int(self.parents.shape[0])

    def reset(self) -> None:
        self.local[:] = self.rest_local

    def set_local(self, indices: npt.ArrayLike, matrices: npt.ArrayLike) -> None:
        """Replace the local transforms of some joints (row-major [n, 4, 4] or [n, 16])."""
        idx = np.asarray(indices, dtype=np.intp)
        m = np.asarray(matrices, dtype=np.float64).reshape(len(idx), 4, 4)
        self.local[idx] = m

    def solve(self) -> npt.NDArray[np.float32]:
        """Global transforms and skin matrices for the current local transforms.

        Returns the skin matrices as float32 [J, 12] (the top three rows, row-major), the
        layout the skinning kernels read.
        """
        eff = np.matmul(self.pre, self.local, out=self._eff) if self.has_pre else self.local
        g = self.globals
        for level, idx in enumerate(self.levels):
            if level == 0:
                g[idx] = eff[idx]
            else:
                g[idx] = np.matmul(g[self.parents[idx]], eff[idx])
        np.matmul(g, self.inverse_bind, out=self.skin)
        self.skin32[:] = self.skin[:, :3, :].reshape(-1, 12)
        return self.skin32
