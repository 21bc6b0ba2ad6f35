"""Linear blend skinning with top-k influences: v' = sum_j w_vj S_j v (ARF.md section 8).

The numpy backend blends the skin matrices per vertex with one sparse product (the
weights as a CSR matrix [V, J] times the [J, 12] affine skin matrices: C loops, no [V, k,
12] temporaries), then applies them. It reaches about 35 M vertices/s on one core here,
where gathering matrices with fancy indexing reaches 12 (PERF.md section 3).
The optional `numba` backend (`pip install arfsec[fast]`) fuses both steps in one pass
over the vertices and spreads vertices over the cores.
"""

from __future__ import annotations

import importlib.util
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy import sparse

__all__ = ["Backend", "SkinKernel", "numba_available"]

try:  # scipy's C kernel behind `csr @ dense`, which accumulates into a caller's buffer
    from scipy.sparse._sparsetools import csr_matvecs as _csr_matvecs
except ImportError:  # pragma: no cover - older or future scipy: fall back to the public operator
    _csr_matvecs = None

F32 = npt.NDArray[np.float32]
Backend = Literal["auto", "numpy", "numba"]


def numba_available() -> bool:
    return importlib.util.find_spec("numba") is not None


class SkinKernel:
    def __init__(
        self,
        joints: npt.NDArray[np.integer],
        weights: F32,
        joint_count: int,
        *,
        backend: Backend = "auto",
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
        if backend == "auto":
            backend = "numba" if numba_available() else "numpy"
        self.backend: Backend = backend
        if backend == "numba":
            from arfsec.animate import _numba_kernels

            self._numba = _numba_kernels.skin
        else:
            self._csr = sparse.csr_matrix(
                (self.weights.ravel(), self.joints.ravel(), np.arange(0, V * k + 1, k)), shape=(V, joint_count)
            )
            # Reused output of the sparse product: a fresh 4.8 MB array per frame would
            # cost more in page faults than the product itself (PERF.md section 1).
            self._blended = np.zeros((V, 12), dtype=np.float32)

    def apply(self, skin: F32, positions: F32, out: F32) -> F32:
        """Skin `positions` [V, 3] with skin matrices `skin` [J, 12] (row-major 3x4) into `out`."""
        if skin.shape != (self.joint_count, 12):
            raise ValueError(f"skin matrices must be [{self.joint_count}, 12]")
        if self.backend == "numba":
            self._numba(self.joints, self.weights, skin, positions, out)
            return out
        blended = self._blend(np.ascontiguousarray(skin, dtype=np.float32)).reshape(-1, 3, 4)  # [V, 3, 4]
        np.einsum("vij,vj->vi", blended[:, :, :3], positions, out=out)
        np.add(out, blended[:, :, 3], out=out)
        return out

    def _blend(self, skin: F32) -> F32:
        """Per-vertex blended matrices [V, 12] = weights (CSR) @ skin matrices, into a reused buffer."""
        if _csr_matvecs is None:
            return np.asarray(self._csr @ skin, dtype=np.float32)
        out = self._blended
        out.fill(0.0)
        c = self._csr
        _csr_matvecs(c.shape[0], c.shape[1], 12, c.indptr, c.indices, c.data, skin.ravel(), out.ravel())
        return out
