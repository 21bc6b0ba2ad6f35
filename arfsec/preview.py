"""Small software renders of deformed meshes, so a person can look at a result.

A z-buffered point rasteriser in numpy: every triangle is sampled at barycentric points
(more for larger triangles, so surfaces close without holes), projected orthographically,
and the nearest sample per pixel wins, shaded by its triangle's normal. Good enough to
see a smile or a wave; it is not a renderer.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from arfsec.codec.png import encode_png

__all__ = ["render_mesh", "render_png"]

_LIGHT = np.array([0.35, 0.5, 0.8])
_LIGHT = _LIGHT / np.linalg.norm(_LIGHT)


def render_mesh(
    positions: npt.NDArray[np.floating],
    faces: npt.NDArray[np.integer],
    *,
    size: int = 512,
    view: str = "front",
    colour: tuple[int, int, int] = (222, 170, 150),
    bounds: tuple[npt.NDArray[np.floating], npt.NDArray[np.floating]] | None = None,
    landmarks: npt.NDArray[np.floating] | None = None,
) -> npt.NDArray[np.uint8]:
    """An RGB image [size, size, 3]. `bounds` (min, max) keeps the framing fixed across frames."""
    p = np.asarray(positions, dtype=np.float64)
    if view == "side":
        p = p[:, [2, 1, 0]] * np.array([1.0, 1.0, -1.0])
    elif view != "front":
        raise ValueError("view must be 'front' or 'side'")
    tri = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    lo, hi = (p.min(axis=0), p.max(axis=0)) if bounds is None else (np.asarray(bounds[0]), np.asarray(bounds[1]))
    span = float(max(hi[0] - lo[0], hi[1] - lo[1])) * 1.1 or 1.0
    centre = (lo + hi) / 2
    scale = size / span

    def to_px(q: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        x = ((q[:, 0] - centre[0]) * scale + size / 2).astype(np.int64)
        y = (size / 2 - (q[:, 1] - centre[1]) * scale).astype(np.int64)
        return x, y

    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    n = np.cross(b - a, c - a)
    length = np.linalg.norm(n, axis=1)
    keep = length > 0
    a, b, c, n, length = a[keep], b[keep], c[keep], n[keep], length[keep]
    n /= length[:, None]
    shade = 0.25 + 0.75 * np.abs(n @ _LIGHT)
    area_px = 0.5 * np.abs(n[:, 2] * length) * scale * scale
    per = np.clip(np.ceil(area_px * 6), 3, 400).astype(np.int64)
    owner = np.repeat(np.arange(len(a)), per)
    rng = np.random.default_rng(0)
    u, v = rng.random(len(owner)), rng.random(len(owner))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    pts = a[owner] + u[:, None] * (b - a)[owner] + v[:, None] * (c - a)[owner]
    pts = np.concatenate([pts, a, b, c])
    owner = np.concatenate([owner, np.arange(len(a)), np.arange(len(a)), np.arange(len(a))])
    x, y = to_px(pts)
    inside = (x >= 0) & (x < size) & (y >= 0) & (y < size)
    x, y, z, owner = x[inside], y[inside], pts[inside, 2], owner[inside]
    pix = y * size + x
    order = np.lexsort((-z, pix))  # per pixel, the largest z (nearest to a viewer at +Z) first
    pix, owner = pix[order], owner[order]
    first = np.ones(len(pix), dtype=bool)
    first[1:] = pix[1:] != pix[:-1]
    img = np.full((size * size, 3), 250.0)
    img[pix[first]] = np.asarray(colour, dtype=np.float64) * shade[owner[first], None]
    out = img.reshape(size, size, 3)
    if landmarks is not None and len(landmarks):
        lp = np.asarray(landmarks, dtype=np.float64)
        if view == "side":
            lp = lp[:, [2, 1, 0]] * np.array([1.0, 1.0, -1.0])
        lx, ly = to_px(lp)
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                ok = (lx + dx >= 0) & (lx + dx < size) & (ly + dy >= 0) & (ly + dy < size)
                out[ly[ok] + dy, lx[ok] + dx] = (30, 90, 220)
    image: npt.NDArray[np.uint8] = np.clip(out, 0, 255).astype(np.uint8)
    return image


def render_png(positions: npt.NDArray[np.floating], faces: npt.NDArray[np.integer], **kwargs: object) -> bytes:
    return encode_png(render_mesh(positions, faces, **kwargs))  # type: ignore[arg-type]
