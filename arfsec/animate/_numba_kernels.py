"""Compiled kernels for the optional `fast` extra (numba). Imported only when selected.

One fused pass per vertex: blend the k skin matrices with scalar accumulators (no
temporaries), apply to the position, write. Two builds of the same loop: `skin_serial`
(one thread) and `skin_parallel` (`prange` over vertices; each vertex is independent, so
the result does not depend on the thread count). On this shared 2-core machine the
parallel build measured slower than the serial one (threads fighting other work), and its
cached load pulls in numba's threading layer, so the serial build is the default
(`benchmarks/bench_deform.py` prints both).

Both are `cache=True`: the machine code is written next to this file on first use and
loaded afterwards. `warm_up` loads (or compiles) a kernel on a one-vertex mesh, so that
cost is paid when the kernel is built, not inside the first frame.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numba import prange


@numba.njit(nogil=True, boundscheck=False, fastmath=True, cache=True)
def skin_serial(joints: Any, weights: Any, skin: Any, positions: Any, out: Any) -> None:  # pragma: no cover
    V, k = joints.shape
    for v in range(V):
        b0 = b1 = b2 = b3 = b4 = b5 = b6 = b7 = b8 = b9 = b10 = b11 = np.float32(0.0)
        for i in range(k):
            w = weights[v, i]
            j = joints[v, i]
            b0 += w * skin[j, 0]
            b1 += w * skin[j, 1]
            b2 += w * skin[j, 2]
            b3 += w * skin[j, 3]
            b4 += w * skin[j, 4]
            b5 += w * skin[j, 5]
            b6 += w * skin[j, 6]
            b7 += w * skin[j, 7]
            b8 += w * skin[j, 8]
            b9 += w * skin[j, 9]
            b10 += w * skin[j, 10]
            b11 += w * skin[j, 11]
        x = positions[v, 0]
        y = positions[v, 1]
        z = positions[v, 2]
        out[v, 0] = b0 * x + b1 * y + b2 * z + b3
        out[v, 1] = b4 * x + b5 * y + b6 * z + b7
        out[v, 2] = b8 * x + b9 * y + b10 * z + b11


@numba.njit(parallel=True, nogil=True, boundscheck=False, fastmath=True, cache=True)
def skin_parallel(joints: Any, weights: Any, skin: Any, positions: Any, out: Any) -> None:  # pragma: no cover
    V, k = joints.shape
    for v in prange(V):
        b0 = b1 = b2 = b3 = b4 = b5 = b6 = b7 = b8 = b9 = b10 = b11 = np.float32(0.0)
        for i in range(k):
            w = weights[v, i]
            j = joints[v, i]
            b0 += w * skin[j, 0]
            b1 += w * skin[j, 1]
            b2 += w * skin[j, 2]
            b3 += w * skin[j, 3]
            b4 += w * skin[j, 4]
            b5 += w * skin[j, 5]
            b6 += w * skin[j, 6]
            b7 += w * skin[j, 7]
            b8 += w * skin[j, 8]
            b9 += w * skin[j, 9]
            b10 += w * skin[j, 10]
            b11 += w * skin[j, 11]
        x = positions[v, 0]
        y = positions[v, 1]
        z = positions[v, 2]
        out[v, 0] = b0 * x + b1 * y + b2 * z + b3
        out[v, 1] = b4 * x + b5 * y + b6 * z + b7
        out[v, 2] = b8 * x + b9 * y + b10 * z + b11


KERNELS = {"serial": skin_serial, "parallel": skin_parallel}


def warm_up(kernel: Any) -> None:
    """Load the cached machine code (or compile it) for the argument types `SkinKernel` passes."""
    joints = np.zeros((1, 1), np.int32)
    weights = np.ones((1, 1), np.float32)
    kernel(joints, weights, np.zeros((1, 12), np.float32), np.zeros((1, 3), np.float32),
           np.empty((1, 3), np.float32))
