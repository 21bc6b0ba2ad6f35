"""Linear blend skinning with top-k influences: v' = sum_j w_vj S_j v (ARF.md section 8).

The numpy backend is two sparse products in scipy's C loops (`_csr`: loaded without importing
`scipy.sparse`, ~300 ms of every `arf animate`), into reused buffers. The first
blends the skin matrices per vertex: the weights as a CSR matrix [V, J] times the [J, 12]
affine skin matrices, with no [V, k, 12] temporaries. The second applies the [V, 3, 4] blends:
they are, as they lie in memory, the data of a block-diagonal matrix [3V, 3V + 1] whose
structure is fixed (row 3v + i reads x, y, z of vertex v and a constant 1 at the end of the
position vector), so one matrix-vector product gives every skinned coordinate, translation
included. That is 0.9 ms at 100k vertices where the `einsum` it replaced took 2.2 ms, and the
positions are copied contiguously rather than into a homogeneous [V, 4] buffer (0.75 ms).
The optional `numba` backend
(`pip install arfsec[fast]`) fuses both steps in one pass over the vertices; its
single-threaded build is the default (`ARFSEC_NUMBA_PARALLEL=1` picks the `prange` one),
because on a shared 2-core machine the threaded build measured 4x slower per frame and
twice as slow to load (`benchmarks/bench_deform.py` prints both).

Choosing (`choose_backend`), in order:
1. an explicit `numpy` or `numba` wins (numba not installed: `UsageError`);
2. `auto` defers to `$ARFSEC_BACKEND` when it is set (`auto`, `numpy` or `numba`);
3. `auto` without numba installed is numpy;
4. `auto` picks numba when the skinning work (frames x vertices) pays for loading it:
   `frames * vertices >= AUTO_NUMBA_MIN_WORK`, or any work at all once the kernel is
   already loaded in this process; unknown frames count as one.

A numba kernel is loaded (from numba's cache, or compiled on first use) when the
`SkinKernel` is built, not inside the first frame.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from arfsec.animate._csr import csr_matvec as _csr_matvec
from arfsec.animate._csr import csr_matvecs as _csr_matvecs
from arfsec.errors import UsageError

__all__ = ["AUTO_NUMBA_MIN_WORK", "BACKENDS", "Backend", "SkinKernel", "choose_backend", "numba_available"]

F32 = npt.NDArray[np.float32]
Backend = Literal["auto", "numpy", "numba"]
BACKENDS: tuple[Backend, ...] = ("auto", "numpy", "numba")

#: Vertex-frames from which numba pays for itself. Its fixed cost in a fresh process is the
#: import plus the cached kernel's load: 0.5-0.76 s on this machine idle, 1.4 s in a slow spell
#: (issue 15, `bench_deform.py --cli`). Since the numpy kernel's block-diagonal application, numba
#: saves 12-20 ns per vertex-frame (the sample's whole frame 1.17 against 0.79 ms at 30k
#: vertices; 0.61 ms a frame in `arf animate` of 1,000 frames). 0.6 s / 12 ns = 50 M and
#: 1.4 s / 20 ns = 70 M: 60 M, so the sample's 181 frames (5.4 M vertex-frames) and 1,000 frames
#: (30 M, where numba measured 4.29 s against numpy's 3.63 from the CLI) stay on numpy, and a
#: 100k-vertex body goes to numba from 600 frames.
AUTO_NUMBA_MIN_WORK = 60_000_000


def numba_available() -> bool:
    return importlib.util.find_spec("numba") is not None


def _numba_loaded() -> bool:
    return "arfsec.animate._numba_kernels" in sys.modules


def choose_backend(backend: str = "auto", *, vertices: int = 0, frames: int | None = None) -> Backend:
    """The backend `backend` resolves to for this much work (the module docstring's rule)."""
    if backend not in BACKENDS:
        raise UsageError(f"backend {backend!r} is not one of {', '.join(BACKENDS)}", field="backend")
    if backend == "auto":
        env = os.environ.get("ARFSEC_BACKEND", "").strip().lower()
        if env:
            if env not in BACKENDS:
                raise UsageError(f"ARFSEC_BACKEND={env!r} is not one of {', '.join(BACKENDS)}",
                                 field="ARFSEC_BACKEND")
            backend = env
    if backend == "numba":
        if not numba_available():
            raise UsageError("the numba backend needs the `fast` extra (pip install arfsec[fast])", field="backend")
        return "numba"
    if backend == "numpy" or not numba_available():
        return "numpy"
    work = vertices * max(1, frames or 1)
    if _numba_loaded() and work > 0:
        return "numba"
    return "numba" if work >= AUTO_NUMBA_MIN_WORK else "numpy"


class SkinKernel:
    def __init__(
        self,
        joints: npt.NDArray[np.integer],
        weights: F32,
        joint_count: int,
        *,
        backend: Backend = "auto",
        frames: int | None = None,
    ) -> None:
        V, k = joints.shape
        if weights.shape != (V, k):
            raise ValueError(f"weights {list(weights.shape)} do not match joints {list(joints.shape)}")
        if V and (int(joints.max()) >= joint_count or int(joints.min()) < 0):
            raise ValueError(f"joint indices must be in 0..{joint_count - 1}")
        self.vertex_count = V
        self.joint_count = joint_count
        self.joints = np.ascontiguousarray(joints, dtype=np.int32)
        self.weights = np.ascontiguousarray(weights, dtype=np.float32)
        self.backend: Backend = choose_backend(backend, vertices=V, frames=frames)
        self._numba: Any = None
        if self.backend == "numba":
            from arfsec.animate import _numba_kernels

            parallel = os.environ.get("ARFSEC_NUMBA_PARALLEL", "") == "1"
            self._numba = _numba_kernels.KERNELS["parallel" if parallel else "serial"]
            _numba_kernels.warm_up(self._numba)  # the load happens here, not in the first frame
            return
        # The weights as a CSR matrix [V, J]: k entries per row, as they lie in memory.
        index = np.int32 if max(12 * V, V * k) < 2**31 - 1 else np.int64
        self._weight_rows = np.arange(0, V * k + 1, k, dtype=index)
        self._weight_cols = self.joints.ravel().astype(index, copy=False)
        self._weights_csr: Any = None  # scipy's public CSR matrix, only where `_csr` found no kernels
        # Reused buffers: a fresh 4.8 MB array per frame would cost more in page faults than
        # the product itself (PERF.md section 1).
        self._blended = np.zeros((V, 12), dtype=np.float32)
        # The block-diagonal application (module docstring): row 3v + i holds the blend's row i
        # (four values, where `_blended` keeps them) and reads x, y, z of vertex v, then the 1
        # that ends `_xyz1`.
        columns = np.empty((V, 3, 4), dtype=index)
        columns[:, :, :3] = np.arange(0, 3 * V, 3, dtype=index)[:, None, None] + np.arange(3, dtype=index)
        columns[:, :, 3] = 3 * V
        self._apply_cols = columns.ravel()
        self._apply_rows = np.arange(0, 12 * V + 1, 4, dtype=index)
        self._xyz1 = np.ones(3 * V + 1, dtype=np.float32)  # [x0, y0, z0, x1, ..., 1]

    def apply(self, skin: F32, positions: F32, out: F32) -> F32:
        """Skin `positions` [V, 3] with skin matrices `skin` [J, 12] (row-major 3x4) into `out`."""
        if skin.shape != (self.joint_count, 12):
            raise ValueError(f"skin matrices must be [{self.joint_count}, 12]")
        skin = np.ascontiguousarray(skin, dtype=np.float32)
        if self._numba is not None:
            self._numba(self.joints, self.weights, skin, np.ascontiguousarray(positions, dtype=np.float32), out)
            return out
        blended = self._blend(skin)  # [V, 12]
        V = self.vertex_count
        xyz1 = self._xyz1
        xyz1[:-1].reshape(V, 3)[...] = positions
        if _csr_matvec is None or out.dtype != np.float32 or not out.flags.c_contiguous:
            m = blended.reshape(V, 3, 4)
            np.einsum("vij,vj->vi", m[:, :, :3], xyz1[:-1].reshape(V, 3), out=out)
            out += m[:, :, 3]
            return out
        out.fill(0.0)
        _csr_matvec(3 * V, 3 * V + 1, self._apply_rows, self._apply_cols, blended.ravel(), xyz1, out.ravel())
        return out

    def _blend(self, skin: F32) -> F32:
        """Per-vertex blended matrices [V, 12] = weights (CSR) @ skin matrices, into a reused buffer."""
        V, J = self.vertex_count, self.joint_count
        out = self._blended
        if _csr_matvecs is None:
            if self._weights_csr is None:  # built once, on the first frame that needs it
                from scipy import sparse

                self._weights_csr = sparse.csr_matrix(
                    (self.weights.ravel(), self._weight_cols, self._weight_rows), shape=(V, J))
            out[...] = self._weights_csr @ skin
            return out
        out.fill(0.0)
        _csr_matvecs(V, J, 12, self._weight_rows, self._weight_cols, self.weights.ravel(), skin.ravel(), out.ravel())
        return out
