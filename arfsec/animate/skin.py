"""Linear blend skinning with top-k influences: v' = sum_j w_vj S_j v (ARF.md section 8).

The numpy backend blends the skin matrices per vertex with one sparse product (the
weights as a CSR matrix [V, J] times the [J, 12] affine skin matrices: C loops, no [V, k,
12] temporaries, into a reused [V, 12] buffer), then applies the [V, 3, 4] blends to
homogeneous positions [V, 4] (a reused buffer whose last column is 1) in one contiguous
einsum, so the translation needs no second pass. The optional `numba` backend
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
from typing import Any, Literal, cast

import numpy as np
import numpy.typing as npt
from scipy import sparse

from arfsec.errors import UsageError

__all__ = ["AUTO_NUMBA_MIN_WORK", "BACKENDS", "Backend", "SkinKernel", "choose_backend", "numba_available"]

try:  # scipy's C kernel behind `csr @ dense`, which accumulates into a caller's buffer
    from scipy.sparse._sparsetools import csr_matvecs as _csr_matvecs
except ImportError:  # pragma: no cover - older or future scipy: fall back to the public operator
    _csr_matvecs = None

F32 = npt.NDArray[np.float32]
Backend = Literal["auto", "numpy", "numba"]
BACKENDS: tuple[Backend, ...] = ("auto", "numpy", "numba")

#: Vertex-frames from which numba pays for itself. Its fixed cost in a fresh process is the
#: import plus the cached kernel's load, 0.5-0.76 s on this machine idle (issue 15; 2.3-2.5 s
#: under a load of 7 on 2 cores, `bench_deform.py --cli`); it saves 40-45 ns per vertex-frame
#: over numpy (numpy ~60 ns, numba serial ~17 ns at 100k vertices; the saving scales with the
#: load as the fixed cost does). 0.6 s / 40 ns = 15 M: the sample's 181 frames x 30k vertices (5.4 M)
#: stay on numpy, 1,000 frames of it (30 M) go to numba.
AUTO_NUMBA_MIN_WORK = 15_000_000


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
        self._csr = sparse.csr_matrix(
            (self.weights.ravel(), self.joints.ravel(), np.arange(0, V * k + 1, k)), shape=(V, joint_count)
        )
        # Reused buffers: a fresh 4.8 MB array per frame would cost more in page faults than
        # the product itself (PERF.md section 1).
        self._blended = np.zeros((V, 12), dtype=np.float32)
        self._homogeneous = np.ones((V, 4), dtype=np.float32)  # [x, y, z, 1]

    def apply(self, skin: F32, positions: F32, out: F32) -> F32:
        """Skin `positions` [V, 3] with skin matrices `skin` [J, 12] (row-major 3x4) into `out`."""
        if skin.shape != (self.joint_count, 12):
            raise ValueError(f"skin matrices must be [{self.joint_count}, 12]")
        skin = np.ascontiguousarray(skin, dtype=np.float32)
        if self._numba is not None:
            self._numba(self.joints, self.weights, skin, np.ascontiguousarray(positions, dtype=np.float32), out)
            return out
        blended = self._blend(skin).reshape(-1, 3, 4)  # [V, 3, 4]
        p4 = self._homogeneous
        p4[:, :3] = positions
        np.einsum("vij,vj->vi", blended, p4, out=out)
        return out

    def _blend(self, skin: F32) -> F32:
        """Per-vertex blended matrices [V, 12] = weights (CSR) @ skin matrices, into a reused buffer."""
        if _csr_matvecs is None:
            return cast(F32, np.asarray(self._csr @ skin, dtype=np.float32))
        out = self._blended
        out.fill(0.0)
        c = self._csr
        _csr_matvecs(c.shape[0], c.shape[1], 12, c.indptr, c.indices, c.data, skin.ravel(), out.ravel())
        return out
