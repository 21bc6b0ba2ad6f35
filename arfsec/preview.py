"""Small software renders of deformed meshes, so a person can look at a result.

A triangle rasteriser in numpy, because previews must work wherever arfsec does (no GPU, no
OpenGL, no imaging library): every triangle is filled pixel by pixel (barycentric coordinates
at pixel centres, so a mesh of twelve triangles looks as solid as one of 100,000), a z-buffer
keeps the nearest surface, and each face is Lambert-shaded from its normal (two-sided: the
inside of an open mesh is lit like its outside). The camera is orthographic and framed to the
mesh bounds (or to `bounds`, to keep the framing fixed across the frames of an animation), seen
from one of `VIEWS`. It is a preview, not a renderer: no textures, no anti-aliasing.

```python
from arfsec.preview import render_png
png = render_png(positions, faces, view="three-quarter", size=512)
```

Per render, in order: project the vertices into the view, fit the camera (10% margin), drop
faces of zero area, shade each face, then fill the faces in batches of at most `_BATCH`
candidate pixels (memory does not grow with triangle size) and depth-test each batch against
the z-buffer; landmarks are drawn last, on top.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from arfsec.codec.png import encode_png
from arfsec.errors import UsageError

__all__ = ["VIEWS", "Camera", "frame_camera", "render_mesh", "render_png"]

#: View name -> (azimuth about +Y, elevation), degrees. The avatar faces +Z (glTF); `side`
#: looks at its right side with the face to the image's right; `three-quarter` turns the
#: front a third of the way there and looks slightly down.
VIEWS: dict[str, tuple[float, float]] = {
    "front": (0.0, 0.0),
    "side": (-90.0, 0.0),
    "three-quarter": (-35.0, 12.0),
}

_LIGHT = np.array([0.35, 0.55, 0.75])  # in camera space: from the upper right, in front
_LIGHT = _LIGHT / np.linalg.norm(_LIGHT)
_AMBIENT, _DIFFUSE = 0.25, 0.75
_BATCH = 1 << 16  # candidate pixels filled at once (about 6 MB of temporaries)
_MARGIN = 1.1


class Camera:
    """An orthographic camera: `rotation` (rows: right, up, towards the viewer), then a 2-D
    fit of the image. Depth is the third camera coordinate: larger is nearer."""

    def __init__(self, rotation: npt.NDArray[np.float64], centre: npt.NDArray[np.float64], scale: float,
                 size: int) -> None:
        self.rotation = rotation
        self.centre = centre
        self.scale = scale
        self.size = size

    def view_space(self, p: npt.ArrayLike) -> npt.NDArray[np.float64]:
        out: npt.NDArray[np.float64] = np.asarray(p, dtype=np.float64).reshape(-1, 3) @ self.rotation.T
        return out

    def to_pixels(self, q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """View-space points -> continuous pixel coordinates (x right, y down), depth kept."""
        out = np.empty_like(q)
        out[:, 0] = (q[:, 0] - self.centre[0]) * self.scale + self.size / 2
        out[:, 1] = self.size / 2 - (q[:, 1] - self.centre[1]) * self.scale
        out[:, 2] = q[:, 2]
        return out


def _rotation(view: str) -> npt.NDArray[np.float64]:
    if view not in VIEWS:
        raise UsageError(f"view {view!r} is not one of {', '.join(VIEWS)}", field="view")
    az, el = (math.radians(a) for a in VIEWS[view])
    towards = np.array([math.sin(az) * math.cos(el), math.sin(el), math.cos(az) * math.cos(el)])
    right = np.cross([0.0, 1.0, 0.0], towards)
    right /= np.linalg.norm(right)
    up = np.cross(towards, right)
    return np.stack([right, up, towards])


def frame_camera(
    positions: npt.ArrayLike,
    *,
    view: str = "front",
    size: int = 512,
    bounds: tuple[npt.ArrayLike, npt.ArrayLike] | None = None,
) -> Camera:
    """The camera that fits `positions` (or the box `bounds` = (min, max)) into the image."""
    rot = _rotation(view)
    if bounds is None:
        pts = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    else:
        lo, hi = (np.asarray(b, dtype=np.float64).reshape(3) for b in bounds)
        pts = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    q = pts @ rot.T
    qlo, qhi = q.min(axis=0), q.max(axis=0)
    span = float(max(qhi[0] - qlo[0], qhi[1] - qlo[1])) * _MARGIN
    if not math.isfinite(span) or span <= 0:
        span = 1.0
    return Camera(rot, (qlo + qhi) / 2, size / span, size)


def render_mesh(
    positions: npt.NDArray[np.floating],
    faces: npt.NDArray[np.integer],
    *,
    size: int = 512,
    view: str = "front",
    colour: tuple[int, int, int] = (222, 170, 150),
    bounds: tuple[npt.NDArray[np.floating], npt.NDArray[np.floating]] | None = None,
    landmarks: npt.NDArray[np.floating] | None = None,
    face_colours: npt.ArrayLike | None = None,
    background: tuple[int, int, int] = (250, 250, 250),
) -> npt.NDArray[np.uint8]:
    """An RGB image [size, size, 3] of the shaded, depth-tested triangles.

    `bounds` (min, max) fixes the framing across frames; `face_colours` ([T, 3], 0..255)
    overrides `colour` per triangle.
    """
    if size < 1:
        raise UsageError(f"size must be >= 1, not {size}", field="size")
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    tri = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if tri.size and (int(tri.min()) < 0 or int(tri.max()) >= len(p)):
        raise UsageError(f"faces index vertices outside 0..{len(p) - 1}", field="faces")
    cam = frame_camera(p, view=view, size=size, bounds=bounds)
    v = cam.view_space(p)
    q = cam.to_pixels(v)
    a, b, c = v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]
    normal = np.cross(b - a, c - a)
    length = np.linalg.norm(normal, axis=1)
    keep = np.flatnonzero(length > 0)
    normal = normal[keep] / length[keep, None]
    normal[normal[:, 2] < 0] *= -1  # two-sided: the side facing the viewer is lit
    shade = _AMBIENT + _DIFFUSE * np.clip(normal @ _LIGHT, 0.0, 1.0)
    if face_colours is None:
        base = np.broadcast_to(np.asarray(colour, dtype=np.float64), (len(keep), 3))
    else:
        fc = np.asarray(face_colours, dtype=np.float64).reshape(-1, 3)
        if len(fc) != len(tri):
            raise UsageError(f"face_colours has {len(fc)} rows for {len(tri)} faces", field="face_colours")
        base = fc[keep]
    face_rgb = base * shade[:, None]

    owner = _rasterise(q, tri[keep], size)
    img = np.empty((size * size, 3), dtype=np.float64)
    img[:] = background
    hit = owner >= 0
    img[hit] = face_rgb[owner[hit]]
    out = img.reshape(size, size, 3)
    if landmarks is not None and len(landmarks):
        lq = cam.to_pixels(cam.view_space(landmarks))
        lx, ly = np.floor(lq[:, 0]).astype(np.int64), np.floor(lq[:, 1]).astype(np.int64)
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                ok = (lx + dx >= 0) & (lx + dx < size) & (ly + dy >= 0) & (ly + dy < size)
                out[ly[ok] + dy, lx[ok] + dx] = (30, 90, 220)
    image: npt.NDArray[np.uint8] = np.clip(np.rint(out), 0, 255).astype(np.uint8)
    return image


def _rasterise(q: npt.NDArray[np.float64], tri: npt.NDArray[np.int64], size: int) -> npt.NDArray[np.int64]:
    """Per pixel (row-major), the index into `tri` of the nearest triangle covering its centre, or -1."""
    zbuf = np.full(size * size, -np.inf)
    owner = np.full(size * size, -1, dtype=np.int64)
    if not len(tri):
        return owner
    x, y, z = q[tri, 0], q[tri, 1], q[tri, 2]  # [T, 3] each
    area2 = (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (x[:, 2] - x[:, 0]) * (y[:, 1] - y[:, 0])
    # Pixel i covers its centre i + 0.5: the candidates are the centres inside the bounding box.
    bx0 = np.clip(np.ceil(x.min(axis=1) - 0.5), 0, size).astype(np.int64)
    bx1 = np.clip(np.floor(x.max(axis=1) - 0.5), -1, size - 1).astype(np.int64)
    by0 = np.clip(np.ceil(y.min(axis=1) - 0.5), 0, size).astype(np.int64)
    by1 = np.clip(np.floor(y.max(axis=1) - 0.5), -1, size - 1).astype(np.int64)
    w = np.maximum(bx1 - bx0 + 1, 0)
    h = np.maximum(by1 - by0 + 1, 0)
    live = np.flatnonzero((w * h > 0) & (np.abs(area2) > 1e-12))
    if not len(live):
        return owner
    counts = (w * h)[live]
    ends = np.cumsum(counts)
    start = 0
    while start < len(live):
        base = int(ends[start - 1]) if start else 0
        stop = max(int(np.searchsorted(ends, base + _BATCH, side="right")), start + 1)
        _fill(live[start:stop], counts[start:stop], x, y, z, area2, bx0, by0, w, size, zbuf, owner)
        start = stop
    return owner


def _fill(ids: npt.NDArray[np.int64], counts: npt.NDArray[np.int64], x: npt.NDArray[np.float64],
          y: npt.NDArray[np.float64], z: npt.NDArray[np.float64], area2: npt.NDArray[np.float64],
          bx0: npt.NDArray[np.int64], by0: npt.NDArray[np.int64], w: npt.NDArray[np.int64], size: int,
          zbuf: npt.NDArray[np.float64], owner: npt.NDArray[np.int64]) -> None:
    """Fill one batch of triangles into the z-buffer."""
    local = np.repeat(np.arange(len(ids)), counts)
    t = ids[local]
    k = np.arange(len(local)) - np.repeat(np.cumsum(counts) - counts, counts)
    px = bx0[t] + k % w[t]
    py = by0[t] + k // w[t]
    cx, cy = px + 0.5, py + 0.5
    x0, y0 = x[t, 0], y[t, 0]
    inv = 1.0 / area2[t]
    b1 = ((cx - x0) * (y[t, 2] - y0) - (x[t, 2] - x0) * (cy - y0)) * inv
    b2 = ((x[t, 1] - x0) * (cy - y0) - (cx - x0) * (y[t, 1] - y0)) * inv
    b0 = 1.0 - b1 - b2
    eps = -1e-9  # a centre on a shared edge belongs to both triangles: no cracks between them
    inside = (b0 >= eps) & (b1 >= eps) & (b2 >= eps)
    t, pix = t[inside], (py * size + px)[inside]
    depth = b0[inside] * z[t, 0] + b1[inside] * z[t, 1] + b2[inside] * z[t, 2]
    order = np.lexsort((-depth, pix))  # per pixel, the nearest (largest depth) first
    pix, t, depth = pix[order], t[order], depth[order]
    first = np.ones(len(pix), dtype=bool)
    first[1:] = pix[1:] != pix[:-1]
    pix, t, depth = pix[first], t[first], depth[first]
    nearer = depth > zbuf[pix]
    zbuf[pix[nearer]] = depth[nearer]
    owner[pix[nearer]] = t[nearer]


def render_png(positions: npt.NDArray[np.floating], faces: npt.NDArray[np.integer], **kwargs: object) -> bytes:
    return encode_png(render_mesh(positions, faces, **kwargs))  # type: ignore[arg-type]
