"""Deformation written plainly (loops, float64): the oracle every fast path must match.

Slow on purpose; tests run it on small meshes only.
"""

from __future__ import annotations

import math


def quat_matrix(q):
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]


def trs(t, r, s):
    rm = quat_matrix(r)
    m = [[rm[i][j] * s[j] for j in range(3)] + [t[i]] for i in range(3)]
    m.append([0.0, 0.0, 0.0, 1.0])
    return m


def matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(4)) for j in range(4)] for i in range(4)]


def globals_of(local, parents):
    out = [None] * len(local)

    def solve(j):
        if out[j] is None:
            out[j] = local[j] if parents[j] < 0 else matmul(solve(parents[j]), local[j])
        return out[j]

    for j in range(len(local)):
        solve(j)
    return out


def skin_matrices(local, parents, ibm, pre=None):
    eff = [matmul(pre[j], local[j]) if pre is not None else local[j] for j in range(len(local))]
    g = globals_of(eff, parents)
    return [matmul(g[j], ibm[j]) for j in range(len(g))]


def blend(base, deltas, weights):
    out = []
    for v, p in enumerate(base):
        q = list(p)
        for k, w in enumerate(weights):
            for c in range(3):
                q[c] += w * deltas[k][v][c]
        out.append(q)
    return out


def skin(positions, joints, weights, mats):
    out = []
    for v, p in enumerate(positions):
        acc = [0.0, 0.0, 0.0]
        for j, w in zip(joints[v], weights[v], strict=True):
            m = mats[j]
            for r in range(3):
                acc[r] += w * (m[r][0] * p[0] + m[r][1] * p[1] + m[r][2] * p[2] + m[r][3])
        out.append(acc)
    return out
