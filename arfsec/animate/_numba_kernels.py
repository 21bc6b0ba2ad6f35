"""Compiled kernels for the optional `fast` extra (numba). Imported only when selected."""

from __future__ import annotations

from typing import Any

import numba
import numpy as np


@numba.njit(cache=True, fastmath=False, nogil=True, boundscheck=False)
def _skin(joints: Any, weights: Any, skin: Any, positions: Any, out: Any) -> None:  # pragma: no cover - compiled
    V, k = joints.shape
    b = np.empty(12, dtype=np.float32)
    for v in range(V):
        for c in range(12):
            b[c] = 0.0
        for i in range(k):
            w = weights[v, i]
            if w != 0.0:
                j = joints[v, i]
                for c in range(12):
                    b[c] += w * skin[j, c]
        x = positions[v, 0]
        y = positions[v, 1]
        z = positions[v, 2]
        out[v, 0] = b[0] * x + b[1] * y + b[2] * z + b[3]
        out[v, 1] = b[4] * x + b[5] * y + b[6] * z + b[7]
        out[v, 2] = b[8] * x + b[9] * y + b[10] * z + b[11]


def skin(joints: Any, weights: Any, skin_matrices: Any, positions: Any, out: Any) -> None:
    _skin(joints, weights, skin_matrices, positions, out)
