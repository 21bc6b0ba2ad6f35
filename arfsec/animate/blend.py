"""Blendshapes: v = v0 + sum_k w_k (v_k - v0), before skinning (ARF.md section 8).

Two kernels, chosen by density at construction:
- dense: one sgemv of the weights against a [K, 3V] delta table, at the cache-bandwidth
  limit of one core (PERF.md section 2);
- region: facial shapes move a small part of the body. The deltas are kept only for the
  union of vertices any shape moves, so a frame reads K x 3|U| floats instead of K x 3V and
  scatters one block back. When few weights are non-zero, the active rows are accumulated
  one by one instead (gathering them would copy them, PERF.md section 2).
Output buffers are caller-owned and reused across frames (first touch is slow here).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import numpy.typing as npt

__all__ = ["BlendshapeKernel"]

F32 = npt.NDArray[np.float32]
Kind = Literal["dense", "region"]


class BlendshapeKernel:
    def __init__(self, base: F32, deltas: F32, *, region_below: float = 0.5, kind: Kind | None = None) -> None:
        """`region_below`: use the region kernel when fewer than this fraction of vertices move."""
        if deltas.ndim != 3 or deltas.shape[1:] != base.shape or base.shape[-1] != 3:
            raise ValueError(f"deltas {list(deltas.shape)} do not match base {list(base.shape)}")
        self.base = np.ascontiguousarray(base, dtype=np.float32)
        self.shape_count = int(deltas.shape[0])
        V = int(base.shape[0])
        moving = np.flatnonzero(np.any(deltas != 0, axis=(0, 2)))
        self.support = moving
        self.density = float(len(moving) / V) if V else 0.0
        self.kind: Kind = kind or ("region" if self.density < region_below else "dense")
        if self.kind == "region":
            self.table = np.ascontiguousarray(deltas[:, moving, :].reshape(self.shape_count, -1), dtype=np.float32)
        else:
            self.table = np.ascontiguousarray(deltas.reshape(self.shape_count, -1), dtype=np.float32)
        self._acc = np.empty(self.table.shape[1], dtype=np.float32)
        self._row = np.empty_like(self._acc)

    def apply(self, weights: npt.ArrayLike, out: F32) -> F32:
        """Write the blended positions for `weights` [K] into `out` [V, 3]."""
        w = np.asarray(weights, dtype=np.float32)
        if w.shape != (self.shape_count,):
            raise ValueError(f"expected {self.shape_count} weights, got {w.shape}")
        active = np.flatnonzero(w)
        if self.kind == "dense":
            acc = out.reshape(-1)
            if len(active) * 4 < self.shape_count:
                np.copyto(out, self.base)
                for k in active:
                    np.multiply(self.table[k], w[k], out=self._row)
                    np.add(acc, self._row, out=acc)
            else:
                np.dot(w, self.table, out=acc)
                np.add(acc, self.base.reshape(-1), out=acc)
            return out
        np.copyto(out, self.base)
        if len(active) == 0:
            return out
        if len(active) * 4 < self.shape_count:
            np.multiply(self.table[active[0]], w[active[0]], out=self._acc)
            for k in active[1:]:
                np.multiply(self.table[k], w[k], out=self._row)
                np.add(self._acc, self._row, out=self._acc)
        else:
            np.dot(w, self.table, out=self._acc)
        out[self.support] += self._acc.reshape(-1, 3)
        return out
