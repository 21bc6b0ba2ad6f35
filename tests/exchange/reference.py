"""glTF deformation written plainly from the glTF 2.0 specification: the oracle for the exchange tests.

Straight from the glTF JSON, with loops and float64, sharing no code with the importer: node TRS
or matrix, global transforms up the parent chain, joint matrices = global(joint) @ IBM, weights
over every JOINTS_n/WEIGHTS_n set (renormalised, as the spec recommends and arfsec does), morph
displacements blended before skinning, animation samplers (LINEAR with slerp for rotations,
STEP, CUBICSPLINE) evaluated per channel. Only accessor decoding is borrowed from
`arfsec.codec.gltf` (tested on its own). Slow on purpose; the meshes here are small.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from arfsec.codec.gltf import GltfAsset, load_gltf
from tests.animate.reference import matmul, quat_matrix, trs

__all__ = ["Reference", "matmul", "quat_matrix", "slerp", "trs"]


def apply(m: list[list[float]], p: list[float]) -> list[float]:
    return [m[r][0] * p[0] + m[r][1] * p[1] + m[r][2] * p[2] + m[r][3] for r in range(3)]


def slerp(a: list[float], b: list[float], u: float) -> list[float]:
    d = sum(x * y for x, y in zip(a, b, strict=True))
    if d < 0:
        b, d = [-x for x in b], -d
    if d > 0.9999999:
        q = [x + u * (y - x) for x, y in zip(a, b, strict=True)]
    else:
        th = math.acos(min(d, 1.0))
        wa, wb = math.sin((1 - u) * th) / math.sin(th), math.sin(u * th) / math.sin(th)
        q = [wa * x + wb * y for x, y in zip(a, b, strict=True)]
    n = math.sqrt(sum(x * x for x in q))
    return [x / n for x in q]


class Reference:
    """Poses of one glTF document, computed the slow, obvious way."""

    def __init__(self, data: bytes | GltfAsset) -> None:
        self.asset = data if isinstance(data, GltfAsset) else load_gltf(data)
        self.doc: dict[str, Any] = self.asset.json
        self.nodes = self.doc.get("nodes", [])
        self.parent = {c: i for i, n in enumerate(self.nodes) for c in n.get("children", [])}
        self._decoded: dict[int, np.ndarray] = {}

    def decoded(self, accessor: int) -> np.ndarray:
        """An accessor's values (decoded once: the samplers are read at every frame)."""
        if accessor not in self._decoded:
            self._decoded[accessor] = self.asset.accessor(accessor)
        return self._decoded[accessor]

    # -- animation --------------------------------------------------------------------------------

    def sample(self, anim: int, sampler: int, t: float, path: str) -> list[float]:
        s = self.doc["animations"][anim]["samplers"][sampler]
        times = [float(x) for x in self.decoded(s["input"])]
        raw = np.asarray(self.decoded(s["output"]), dtype=np.float64).reshape(len(times), -1)
        mode = s.get("interpolation", "LINEAR")
        width = raw.shape[1] // 3 if mode == "CUBICSPLINE" else raw.shape[1]
        if mode == "CUBICSPLINE":
            # per key: in-tangent, value, out-tangent; flat weights are [K in, K value, K out]
            raw = raw.reshape(len(times), 3, width)

        def value(k: int) -> list[float]:
            v = list(raw[k, 1]) if mode == "CUBICSPLINE" else list(raw[k])
            if path == "rotation" and mode != "CUBICSPLINE":
                # glTF rotations are unit quaternions; SimpleSkin stores them to 3 digits
                # (|q| = 1.0002), and a slerp is only defined between unit quaternions.
                n = math.sqrt(sum(x * x for x in v))
                v = [x / n for x in v]
            return v

        if t <= times[0]:
            out = value(0)
        elif t >= times[-1]:
            out = value(len(times) - 1)
        else:
            k = max(i for i in range(len(times)) if times[i] <= t)
            t0, t1 = times[k], times[k + 1]
            u = (t - t0) / (t1 - t0)
            if mode == "STEP":
                out = value(k)
            elif mode == "LINEAR":
                a, b = value(k), value(k + 1)
                out = slerp(a, b, u) if path == "rotation" else [x + u * (y - x) for x, y in zip(a, b, strict=True)]
            else:
                dt = t1 - t0
                v0, b0 = list(raw[k, 1]), list(raw[k, 2])
                v1, a1 = list(raw[k + 1, 1]), list(raw[k + 1, 0])
                h = (2 * u**3 - 3 * u**2 + 1, dt * (u**3 - 2 * u**2 + u), -2 * u**3 + 3 * u**2, dt * (u**3 - u**2))
                out = [h[0] * p + h[1] * m + h[2] * q + h[3] * n for p, m, q, n in zip(v0, b0, v1, a1, strict=True)]
        if path == "rotation":
            n = math.sqrt(sum(x * x for x in out))
            out = [x / n for x in out]
        return out

    def overrides(self, anim: int | None, t: float) -> dict[tuple[int, str], list[float]]:
        if anim is None:
            return {}
        out = {}
        for ch in self.doc["animations"][anim]["channels"]:
            target = ch["target"]
            out[(target["node"], target["path"])] = self.sample(anim, ch["sampler"], t, target["path"])
        return out

    # -- transforms -------------------------------------------------------------------------------

    def local(self, i: int, ov: dict[tuple[int, str], list[float]]) -> list[list[float]]:
        n = self.nodes[i]
        if "matrix" in n:
            m = n["matrix"]
            return [[m[c * 4 + r] for c in range(4)] for r in range(4)]  # column-major
        t = ov.get((i, "translation"), n.get("translation", [0.0, 0.0, 0.0]))
        r = ov.get((i, "rotation"), n.get("rotation", [0.0, 0.0, 0.0, 1.0]))
        s = ov.get((i, "scale"), n.get("scale", [1.0, 1.0, 1.0]))
        return trs(t, r, s)

    def world(self, i: int, ov: dict[tuple[int, str], list[float]]) -> list[list[float]]:
        m = self.local(i, ov)
        while i in self.parent:
            i = self.parent[i]
            m = matmul(self.local(i, ov), m)
        return m

    # -- meshes ----------------------------------------------------------------------------------

    def morph_weights(self, node: int, ov: dict[tuple[int, str], list[float]], count: int) -> list[float]:
        if (node, "weights") in ov:
            return ov[(node, "weights")]
        n = self.nodes[node]
        mesh = self.doc["meshes"][n["mesh"]]
        return list(n.get("weights", mesh.get("weights", [0.0] * count)))

    def positions(self, node: int, anim: int | None = None, t: float = 0.0, *,
                  weights: list[float] | None = None) -> np.ndarray:
        """World positions of the mesh on `node` (triangle primitives, concatenated)."""
        ov = self.overrides(anim, t)
        n = self.nodes[node]
        prims = [p for p in self.asset.mesh_primitives(n["mesh"]) if p.mode == 4]
        skin = self.doc["skins"][n["skin"]] if "skin" in n else None
        if skin is not None:
            joints = skin["joints"]
            ibm = (self.asset.accessor(skin["inverseBindMatrices"]).astype(np.float64)
                   if "inverseBindMatrices" in skin else None)
            mats = []
            for k, j in enumerate(joints):
                ib = [[float(ibm[k][c][r]) for c in range(4)] for r in range(4)] if ibm is not None else \
                    [[1.0 if r == c else 0.0 for c in range(4)] for r in range(4)]
                mats.append(matmul(self.world(j, ov), ib))
        else:
            g = self.world(node, ov)
        out = []
        for p in prims:
            w = weights if weights is not None else self.morph_weights(node, ov, len(p.targets))
            for v in range(p.vertex_count):
                pos = [float(x) for x in p.positions[v]]
                for k, target in enumerate(p.targets):
                    if "POSITION" in target:
                        pos = [pos[c] + w[k] * float(target["POSITION"][v][c]) for c in range(3)]
                if skin is None:
                    out.append(apply(g, pos))
                    continue
                pairs = [(int(js[v][i]), float(ws[v][i])) for js, ws in zip(p.joints, p.weights, strict=True)
                         for i in range(4)]
                total = sum(wt for _, wt in pairs)
                acc = [0.0, 0.0, 0.0]
                for j, wt in pairs:
                    if wt:
                        q = apply(mats[j], pos)
                        acc = [acc[c] + wt / total * q[c] for c in range(3)]
                out.append(acc)
        return np.asarray(out)

    def mesh_nodes(self) -> list[int]:
        """Mesh nodes of the default scene, depth first."""
        scenes = self.doc.get("scenes") or []
        roots = scenes[self.doc.get("scene", 0)]["nodes"] if scenes else [
            i for i in range(len(self.nodes)) if i not in self.parent]
        out, stack = [], list(reversed(roots))
        while stack:
            i = stack.pop()
            if "mesh" in self.nodes[i]:
                out.append(i)
            stack.extend(reversed(self.nodes[i].get("children", [])))
        return out
