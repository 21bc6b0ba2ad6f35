"""The preview rasteriser: filled, depth-tested, Lambert-shaded triangles, framed per view."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from arfsec.codec.png import decode_png
from arfsec.errors import UsageError
from arfsec.preview import _AMBIENT, _DIFFUSE, _LIGHT, VIEWS, frame_camera, render_mesh, render_png

BG = np.array([250, 250, 250])

# A cube [-1, 1]^3 as 12 triangles, two per face, in the face order below.
CUBE_V = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
CUBE_F = np.array([
    [0, 1, 3], [0, 3, 2],  # -X
    [4, 6, 7], [4, 7, 5],  # +X
    [0, 4, 5], [0, 5, 1],  # -Y
    [2, 3, 7], [2, 7, 6],  # +Y
    [0, 2, 6], [0, 6, 4],  # -Z
    [1, 5, 7], [1, 7, 3],  # +Z
])
FACE_NAMES = ["-X", "+X", "-Y", "+Y", "-Z", "+Z"]
# One pure colour per cube face (each triangle of a face gets its face's colour).
PALETTE = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 0], [255, 0, 255], [0, 255, 255]])


def _filled(img):
    return np.any(img != BG, axis=2)


def _visible_faces(img):
    """Which cube faces show, by hue (shading scales a colour, so the zero channels stay zero)."""
    px = img.reshape(-1, 3)[_filled(img).reshape(-1)].astype(int)
    seen = {}
    for name, colour in zip(FACE_NAMES, PALETTE, strict=True):
        mask = np.all((px > 0) == (colour > 0), axis=1)
        seen[name] = int(mask.sum())
    return {k for k, v in seen.items() if v > 0}, seen


def _icosahedron():
    t = (1 + 5**0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
                  [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=np.float64)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
                  [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
                  [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    return v, f


def test_a_cube_fills_exactly_its_silhouette():
    # Front view of [-1, 1]^3 at 220 px: span 2 x 1.1 margin -> 100 px per unit, square 10..210.
    img = render_mesh(CUBE_V, CUBE_F, size=220, view="front")
    want = np.zeros((220, 220), dtype=bool)
    want[10:210, 10:210] = True
    assert np.array_equal(_filled(img), want)


@pytest.mark.parametrize("view", list(VIEWS))
def test_a_low_poly_mesh_has_no_holes(view):
    # 20 triangles of about 4,000 pixels each: a point-splat renderer leaves most of them empty.
    v, f = _icosahedron()
    size = 256
    img = render_mesh(v, f, size=size, view=view)
    cam = frame_camera(v, view=view, size=size)
    q = cam.to_pixels(cam.view_space(v))[:, :2]
    hull = ConvexHull(q)
    yy, xx = np.mgrid[0:size, 0:size]
    centres = np.stack([xx.ravel() + 0.5, yy.ravel() + 0.5], axis=1)
    # hull.equations: n . p + d <= 0 inside; distances in pixels (unit normals)
    dist = (centres @ hull.equations[:, :2].T + hull.equations[:, 2]).max(axis=1).reshape(size, size)
    filled = _filled(img)
    assert filled[dist < -1.0].all()  # every pixel inside the outline is covered
    assert not filled[dist > 1.0].any()  # nothing outside it
    assert filled.sum() > 0.5 * (dist < 0).sum()


@pytest.mark.parametrize("order", [[0, 1], [1, 0]])
def test_a_near_triangle_hides_a_far_one(order):
    near = [[-1, -1, 1.0], [1, -1, 1.0], [0, 1, 1.0]]
    far = [[-1, 1, -1.0], [1, 1, -1.0], [0, -1, -1.0]]
    v = np.array(near + far)
    faces = np.array([[0, 1, 2], [3, 4, 5]])[order]
    colours = np.array([[255, 0, 0], [0, 0, 255]])[order]  # near red, far blue, whatever the order
    img = render_mesh(v, faces, size=128, view="front", face_colours=colours).astype(int)
    red = (img[..., 0] > 0) & (img[..., 2] == 0)
    blue = (img[..., 2] > 0) & (img[..., 0] == 0)
    centre = img[64, 64]
    assert centre[0] > 0 and centre[2] == 0  # both cover the centre; the near one wins
    assert red.sum() > blue.sum() > 0  # the far one shows only where the near one is not


@pytest.mark.parametrize(("view", "faces"), [
    ("front", {"+Z"}),
    ("side", {"-X"}),
    ("three-quarter", {"+Z", "-X", "+Y"}),
])
def test_each_view_shows_the_faces_towards_its_camera(view, faces):
    colours = np.repeat(PALETTE, 2, axis=0)
    img = render_mesh(CUBE_V, CUBE_F, size=160, view=view, face_colours=colours)
    seen, counts = _visible_faces(img)
    assert seen == faces, counts


def test_side_view_puts_the_front_to_the_right_and_three_quarter_between():
    # A plank 2 wide (X), 1 high, 0.2 deep, with a nose on +Z.
    v = CUBE_V * np.array([1.0, 0.5, 0.1])
    nose = np.array([[-0.05, -0.05, 0.1], [0.05, -0.05, 0.1], [0.0, 0.05, 0.6], [0.0, -0.05, 0.1],
                     [0.0, 0.05, 0.1]])  # one triangle seen from the front, one from the side
    pts = np.concatenate([v, nose])
    faces = np.concatenate([CUBE_F, [[8, 9, 10], [11, 12, 10]]])
    aspect = {}
    for view in VIEWS:
        img = render_mesh(pts, faces, size=200, view=view)
        cols, rows = np.flatnonzero(_filled(img).any(axis=0)), np.flatnonzero(_filled(img).any(axis=1))
        aspect[view] = (cols[-1] - cols[0]) / (rows[-1] - rows[0])
        if view == "side":
            cam = frame_camera(pts, view=view, size=200)
            tip = cam.to_pixels(cam.view_space(nose[2]))[0]
            assert tip[0] > 150  # the +Z nose points to the image's right
    assert aspect["front"] > aspect["three-quarter"] > aspect["side"]
    assert aspect["front"] == pytest.approx(2.0, abs=0.05) and aspect["side"] == pytest.approx(0.7, abs=0.05)


def test_shading_is_lambert_from_the_face_normal():
    quad = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], dtype=np.float64)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    colour = (200, 100, 50)
    img = render_mesh(quad, faces, size=64, colour=colour)
    want = np.rint(np.array(colour) * (_AMBIENT + _DIFFUSE * _LIGHT[2]))
    assert np.array_equal(img[32, 32], want)
    # tilted away from the light, the same face is darker; turned over, it is lit the same (two-sided)
    tilt = quad @ np.array([[np.cos(1.0), 0, np.sin(1.0)], [0, 1, 0], [-np.sin(1.0), 0, np.cos(1.0)]])
    darker = render_mesh(tilt, faces, size=64, colour=colour)
    assert darker[32, 32].sum() < img[32, 32].sum()
    flipped = render_mesh(quad, faces[:, ::-1], size=64, colour=colour)
    assert np.array_equal(flipped, img)


def test_framing_fits_the_mesh_wherever_it_is_and_bounds_fix_it():
    v = CUBE_V * 0.01 + np.array([100.0, 50.0, -30.0])
    img = render_mesh(v, CUBE_F, size=220)
    rows, cols = np.flatnonzero(_filled(img).any(axis=1)), np.flatnonzero(_filled(img).any(axis=0))
    assert (rows[0], rows[-1], cols[0], cols[-1]) == (10, 209, 10, 209)
    lo, hi = v.min(axis=0) - 0.01, v.max(axis=0) + 0.01  # bounds twice the cube: half the size, centred
    small = _filled(render_mesh(v, CUBE_F, size=220, bounds=(lo, hi)))
    assert small.sum() == 100 * 100 and small[60:160, 60:160].all()


def test_png_and_landmarks_and_refusals():
    png = render_png(CUBE_V, CUBE_F, size=64, view="three-quarter", landmarks=np.array([[0.0, 0.0, 1.0]]))
    img = decode_png(png)
    assert img.shape == (64, 64, 3)
    assert (np.all(img == (30, 90, 220), axis=2)).sum() == 9
    with pytest.raises(UsageError, match="top"):
        render_mesh(CUBE_V, CUBE_F, view="top")
    with pytest.raises(UsageError, match="outside"):
        render_mesh(CUBE_V, CUBE_F + 8)
    with pytest.raises(UsageError, match="face_colours"):
        render_mesh(CUBE_V, CUBE_F, face_colours=[[1, 2, 3]])
    blank = render_mesh(CUBE_V, np.zeros((0, 3), np.int64), size=8)
    assert (blank == 250).all()
