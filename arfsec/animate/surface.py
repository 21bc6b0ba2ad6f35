"""What rides on the deformed surface: landmarks and blended textures (ARF.md section 8)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["TextureBlender", "landmark_positions"]

F32 = npt.NDArray[np.float32]


def landmark_positions(
    positions: F32,
    *,
    vertices: npt.NDArray[np.uint32] | None = None,
    faces: npt.NDArray[np.uint32] | None = None,
    barycentrics: F32 | None = None,
    triangles: npt.NDArray[np.uint32] | None = None,
    out: F32 | None = None,
) -> F32:
    """[L, 3] landmark positions on a (deformed) mesh: vertex landmarks, or points given
    by a triangle index and barycentric weights over that triangle's three corners."""
    if vertices is not None:
        taken: F32 = np.take(positions, vertices, axis=0, out=out)
        return taken
    if faces is None or barycentrics is None or triangles is None:
        raise ValueError("landmarks need vertices, or faces, barycentrics and the mesh triangles")
    corners = positions[triangles[faces]]  # [L, 3 corners, 3]
    res: F32 = np.einsum("lc,lcd->ld", barycentrics, corners).astype(np.float32)
    if out is None:
        return res
    out[:] = res
    return out


class TextureBlender:
    """Blends a texture set's target images by per-target weights.

    `image = target_0 + sum_t w_t (target_t - target_0)`: target 0 is the rest texture, so a
    weight on it alone changes nothing, and weights on the others move towards them
    (docs/format-decisions.md). Images are decoded once; the output buffer is reused.
    """

    def __init__(self, images: list[npt.NDArray[np.uint8]]) -> None:
        if not images:
            raise ValueError("a texture set needs at least one image")
        shape = images[0].shape
        for i, img in enumerate(images):
            if img.shape != shape:
                raise ValueError(f"target {i} is {img.shape}, target 0 is {shape}: sizes must match")
        self.base = images[0].astype(np.float32)
        self.deltas = np.stack([img.astype(np.float32) - self.base for img in images])
        self.weights = np.zeros(len(images), dtype=np.float32)
        self._out = np.empty(shape, dtype=np.float32)
        self._u8 = np.empty(shape, dtype=np.uint8)

    def set_weights(self, indices: npt.ArrayLike, weights: npt.ArrayLike) -> None:
        self.weights[np.asarray(indices, dtype=np.intp)] = np.asarray(weights, dtype=np.float32)

    def image(self) -> npt.NDArray[np.uint8]:
        np.copyto(self._out, self.base)
        for t in np.flatnonzero(self.weights[1:]) + 1:
            self._out += self.weights[t] * self.deltas[t]
        np.clip(self._out, 0, 255, out=self._out)
        np.rint(self._out, out=self._out)
        self._u8[:] = self._out
        return self._u8
