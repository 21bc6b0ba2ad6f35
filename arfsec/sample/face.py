"""The 52 ARKit-named facial blendshapes and named face landmarks for the sample head.

Each shape moves a smooth patch of the head ellipsoid around a facial feature, so deltas
are local (about a third of the head, a few percent of the body): real sparsity for the
sparse blendshape path, and visible motion in previews.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from arfsec.animate.frameworks import ARKIT_BLENDSHAPES

__all__ = ["ARKIT_BLENDSHAPES", "LANDMARKS", "blendshape_targets", "landmark_vertices"]

# Feature points as directions from the head centre (x: avatar's left, y: up, z: forward).
_P = {
    "brow": (0.33, 0.38, 0.86), "browInner": (0.12, 0.36, 0.92), "browOuter": (0.55, 0.36, 0.75),
    "eye": (0.30, 0.16, 0.94), "eyeUpper": (0.30, 0.22, 0.93), "cheek": (0.52, -0.12, 0.85),
    "nose": (0.0, 0.0, 1.0), "noseSide": (0.13, 0.02, 0.99), "mouth": (0.0, -0.40, 0.92),
    "mouthCorner": (0.26, -0.42, 0.87), "upperLip": (0.0, -0.33, 0.94), "lowerLip": (0.0, -0.48, 0.88),
    "chin": (0.0, -0.72, 0.69), "jawSide": (0.55, -0.55, 0.62), "forehead": (0.0, 0.65, 0.76),
}

# name -> (feature, direction, patch radius (unit-sphere distance), amplitude in metres)
_Spec = tuple[str, tuple[float, float, float], float, float]
_SIDED: dict[str, _Spec] = {
    "browDown": ("brow", (0, -1, 0), 0.22, 0.006),
    "browOuterUp": ("browOuter", (0, 1, 0), 0.2, 0.008),
    "cheekSquint": ("cheek", (0, 1, 0.3), 0.22, 0.005),
    "eyeBlink": ("eyeUpper", (0, -1, 0.1), 0.12, 0.012),
    "eyeLookDown": ("eye", (0, -1, 0), 0.08, 0.004),
    "eyeLookIn": ("eye", (-1, 0, 0), 0.08, 0.004),
    "eyeLookOut": ("eye", (1, 0, 0), 0.08, 0.004),
    "eyeLookUp": ("eye", (0, 1, 0), 0.08, 0.004),
    "eyeSquint": ("eye", (0, 1, 0), 0.14, 0.004),
    "eyeWide": ("eyeUpper", (0, 1, 0), 0.12, 0.006),
    "mouthDimple": ("mouthCorner", (0.3, 0, -1), 0.12, 0.004),
    "mouthFrown": ("mouthCorner", (0, -1, 0), 0.14, 0.006),
    "mouthLowerDown": ("lowerLip", (0.2, -1, 0), 0.14, 0.006),
    "mouthPress": ("mouth", (0.2, 0, -1), 0.12, 0.003),
    "mouthSmile": ("mouthCorner", (0.5, 1, -0.2), 0.16, 0.01),
    "mouthStretch": ("mouthCorner", (1, -0.3, 0), 0.14, 0.007),
    "mouthUpperUp": ("upperLip", (0.2, 1, 0), 0.12, 0.005),
    "noseSneer": ("noseSide", (0, 1, 0), 0.12, 0.004),
}
_CENTRAL: dict[str, _Spec] = {
    "browInnerUp": ("browInner", (0, 1, 0), 0.2, 0.008),
    "cheekPuff": ("cheek", (0, 0, 1), 0.45, 0.01),
    "jawForward": ("chin", (0, 0, 1), 0.5, 0.01),
    "jawLeft": ("chin", (1, 0, 0), 0.5, 0.01),
    "jawOpen": ("chin", (0, -1, -0.3), 0.55, 0.025),
    "jawRight": ("chin", (-1, 0, 0), 0.5, 0.01),
    "mouthClose": ("lowerLip", (0, 1, 0), 0.15, 0.006),
    "mouthFunnel": ("mouth", (0, 0, 1), 0.2, 0.008),
    "mouthLeft": ("mouth", (1, 0, 0), 0.25, 0.008),
    "mouthPucker": ("mouth", (0, 0, 1), 0.16, 0.01),
    "mouthRight": ("mouth", (-1, 0, 0), 0.25, 0.008),
    "mouthRollLower": ("lowerLip", (0, 0.5, -1), 0.12, 0.004),
    "mouthRollUpper": ("upperLip", (0, -0.5, -1), 0.12, 0.004),
    "mouthShrugLower": ("lowerLip", (0, 1, 0.3), 0.15, 0.005),
    "mouthShrugUpper": ("upperLip", (0, 1, 0.3), 0.15, 0.004),
    "tongueOut": ("mouth", (0, -0.2, 1), 0.12, 0.02),
}

#: Named face landmarks: (name, feature, mirrored x sign or 0 for central).
LANDMARKS: tuple[tuple[str, str, int], ...] = (
    ("browOuterLeft", "browOuter", 1), ("browInnerLeft", "browInner", 1),
    ("browInnerRight", "browInner", -1), ("browOuterRight", "browOuter", -1),
    ("eyeLeft", "eye", 1), ("eyeRight", "eye", -1), ("noseTip", "nose", 0),
    ("noseLeft", "noseSide", 1), ("noseRight", "noseSide", -1),
    ("mouthCornerLeft", "mouthCorner", 1), ("mouthCornerRight", "mouthCorner", -1),
    ("upperLip", "upperLip", 0), ("lowerLip", "lowerLip", 0), ("chin", "chin", 0),
    ("cheekLeft", "cheek", 1), ("cheekRight", "cheek", -1), ("jawLeft", "jawSide", 1),
    ("jawRight", "jawSide", -1), ("forehead", "forehead", 0),
)


def _spec(name: str) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], float, float]:
    if name in _CENTRAL:
        feat, d, r, a = _CENTRAL[name]
        p = np.array(_P[feat], dtype=np.float64)
        return p, np.array(d, dtype=np.float64), r, a
    for base, (feat, d, r, a) in _SIDED.items():
        for side, sign in (("Left", 1.0), ("Right", -1.0)):
            if name == base + side:
                p = np.array(_P[feat], dtype=np.float64) * np.array([sign, 1.0, 1.0])
                return p, np.array(d, dtype=np.float64) * np.array([sign, 1.0, 1.0]), r, a
    raise KeyError(name)


def _unit_dirs(positions: npt.NDArray[np.floating], centre: npt.NDArray[np.float64],
               radii: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    u = (positions.astype(np.float64) - centre) / radii
    n = np.linalg.norm(u, axis=1, keepdims=True)
    return u / np.where(n == 0, 1.0, n)


def blendshape_targets(
    positions: npt.NDArray[np.float32],
    head_vertices: npt.NDArray[np.int64],
    centre: npt.NDArray[np.float64],
    radii: npt.NDArray[np.float64],
    names: tuple[str, ...] = ARKIT_BLENDSHAPES,
    rng: np.random.Generator | None = None,
) -> npt.NDArray[np.float32]:
    """Absolute target positions [K, V, 3] (ARF stores absolute positions, not deltas)."""
    rng = np.random.default_rng(0) if rng is None else rng
    unit = _unit_dirs(positions[head_vertices], centre, radii)
    out = np.repeat(positions[None, :, :], len(names), axis=0)
    for k, name in enumerate(names):
        p, d, r, amp = _spec(name)
        p = p / np.linalg.norm(p)
        d = d / np.linalg.norm(d)
        dist = np.linalg.norm(unit - p, axis=1)
        w = np.exp(-((dist / r) ** 2))
        w[w < 1e-3] = 0.0
        amp *= 1.0 + 0.1 * rng.standard_normal()
        out[k, head_vertices] += (amp * w[:, None] * d).astype(np.float32)
    return out


def landmark_vertices(
    positions: npt.NDArray[np.float32],
    head_vertices: npt.NDArray[np.int64],
    centre: npt.NDArray[np.float64],
    radii: npt.NDArray[np.float64],
) -> tuple[list[str], npt.NDArray[np.uint32]]:
    """The head vertex nearest to each named landmark."""
    unit = _unit_dirs(positions[head_vertices], centre, radii)
    names, idx = [], []
    for name, feat, sign in LANDMARKS:
        p = np.array(_P[feat]) * np.array([sign if sign else 1.0, 1.0, 1.0])
        p = p / np.linalg.norm(p)
        names.append(name)
        idx.append(int(head_vertices[np.argmin(np.linalg.norm(unit - p, axis=1))]))
    return names, np.asarray(idx, dtype=np.uint32)
