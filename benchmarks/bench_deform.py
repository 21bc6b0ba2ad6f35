"""Deformation speed against baselines and the memory-bandwidth floor, all measured in this run.

    python benchmarks/bench_deform.py [--scale 1.0] [--repeat 30]

Rows: blendshapes (30k vertices x 52 and x 70 shapes: dense worst case and the sample's
face region), linear blend skinning (50k and 100k vertices x 100 joints x 4 influences),
and a whole sample-avatar frame including the decode of that frame's AAUs. Baselines:
naive Python (per vertex, timed on a slice and scaled), plain numpy written the obvious
way, and the floor = bytes the kernel must touch / copy bandwidth measured here.
`--scale` shrinks every size for a quick run.

Skinning rows also give each kernel's ratio to the plain C loop measured in the same run (the
absolute M vertices/s of a loaded shared machine swing 2-3x between runs; the ratio does not),
and numba's single-threaded build beside its `prange` one.

`--cli` (issue 15) times `arf animate` of the sample avatar (30k vertices x --scale) for tracks
of 181 and 1,000 frames with each backend and `auto`: the whole process (`python -m arfsec`,
start-up, numba's import and kernel load included) against `run_animation` in this process
with everything already loaded (the notebook case), alternating round by round, medians of
`--cli-repeat` rounds, and the backend `auto` chose; the last column is the median of the
per-round ratios. `--only-cli` skips the kernel rows.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from _timing import interleaved, median_seconds  # benchmarks run as scripts from this directory

from arfsec.animate.blend import BlendshapeKernel
from arfsec.animate.pose import PoseSolver
from arfsec.animate.skin import SkinKernel, numba_available
from arfsec.animate.transforms import compose_trs, global_transforms


def read_floor(nbytes: int, repeat: int) -> float:
    """Time to stream `nbytes` through one core here (a dot product of a buffer with itself):
    the memory-bandwidth floor for a kernel that must read that much, at that size's cache level."""
    a = np.ones(max(1, nbytes // 4), np.float32)
    return median_seconds(lambda: a @ a, repeat, warm_up=True)


_C_LBS = r"""
#include <stdint.h>
void lbs(int V, int k, const int32_t *J, const float *W, const float *S, const float *P, float *O) {
  for (int v = 0; v < V; v++) {
    float b[12] = {0};
    for (int i = 0; i < k; i++) {
      float w = W[v * k + i]; const float *m = S + J[v * k + i] * 12;
      for (int c = 0; c < 12; c++) b[c] += w * m[c];
    }
    float x = P[3 * v], y = P[3 * v + 1], z = P[3 * v + 2];
    O[3 * v] = b[0] * x + b[1] * y + b[2] * z + b[3];
    O[3 * v + 1] = b[4] * x + b[5] * y + b[6] * z + b[7];
    O[3 * v + 2] = b[8] * x + b[9] * y + b[10] * z + b[11];
  }
}
"""


def c_anchor() -> Callable[..., None] | None:
    """The plain C loop of PERF.md section 3 (gcc -O3 -march=native), if a compiler is here."""
    import ctypes
    import shutil
    import subprocess

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None
    tmp = Path(tempfile.mkdtemp())
    (tmp / "lbs.c").write_text(_C_LBS)
    so = tmp / "lbs.so"
    proc = subprocess.run([cc, "-O3", "-march=native", "-shared", "-fPIC", "-o", str(so), str(tmp / "lbs.c")],
                          capture_output=True, check=False)
    if proc.returncode != 0:
        return None
    fn = ctypes.CDLL(str(so)).lbs
    ptr = ctypes.c_void_p

    def call(joints: np.ndarray, weights: np.ndarray, skin: np.ndarray, pos: np.ndarray, out: np.ndarray) -> None:
        fn(ctypes.c_int(len(pos)), ctypes.c_int(joints.shape[1]), ptr(joints.ctypes.data), ptr(weights.ctypes.data),
           ptr(skin.ctypes.data), ptr(pos.ctypes.data), ptr(out.ctypes.data))

    return call


def row(name: str, seconds: float, base: float | None, floor: float | None, extra: str = "") -> None:
    ratio = f"{base / seconds:8.1f}x" if base else "        "
    fl = f"{floor / seconds:6.2f}" if floor else "      "
    print(f"{name:<44} {seconds * 1e3:10.3f} ms {ratio} {fl}   {extra}")


def bench_blend(V: int, K: int, repeat: int) -> None:
    rng = np.random.default_rng(0)
    base = rng.normal(size=(V, 3)).astype(np.float32)
    dense = rng.normal(size=(K, V, 3)).astype(np.float32) * 0.01
    w = rng.random(K).astype(np.float32)
    out = np.empty_like(base)
    n = 300
    sub = dense[:, :n].tolist()
    bl = base[:n].tolist()
    wl = w.tolist()

    def naive() -> None:
        for v in range(n):
            for c in range(3):
                s = bl[v][c]
                for k in range(K):
                    s += wl[k] * sub[k][v][c]

    t_naive = median_seconds(naive, 3, warm_up=True) * V / n

    def loop() -> None:
        np.copyto(out, base)
        for k in range(K):
            out[...] += w[k] * dense[k]

    t_loop = median_seconds(loop, repeat, warm_up=True)
    kernel = BlendshapeKernel(base, dense)
    t_dense = median_seconds(lambda: kernel.apply(w, out), repeat, warm_up=True)
    floor = read_floor(K * V * 12 + 2 * V * 12, repeat)  # read the table and base once, write out
    print(f"-- blendshapes V={V} K={K}")
    row("naive Python (scaled from 300 vertices)", t_naive, None, None)
    row("plain numpy: loop over shapes", t_loop, t_naive, floor)
    row(f"arfsec {kernel.kind} kernel (all vertices move)", t_dense, t_naive, floor,
        "target <= 1.0 ms" + (" PASS" if t_dense <= 1e-3 else " MISS"))
    region = np.zeros_like(dense)
    face = rng.choice(V, V // 10, replace=False)
    region[:, face] = dense[:, face]
    rk = BlendshapeKernel(base, region)
    sparse_w = np.zeros(K, np.float32)
    sparse_w[rng.choice(K, 6, replace=False)] = 0.7
    t_region = median_seconds(lambda: rk.apply(w, out), repeat, warm_up=True)
    t_few = median_seconds(lambda: rk.apply(sparse_w, out), repeat, warm_up=True)
    rfloor = read_floor(K * len(face) * 12 + 2 * V * 12, repeat)
    row(f"arfsec {rk.kind} kernel (10% face region)", t_region, t_naive, rfloor)
    row("arfsec region kernel, 6 active shapes", t_few, t_naive, None)


def bench_skin(V: int, J: int, repeat: int) -> None:
    rng = np.random.default_rng(1)
    pos = rng.normal(size=(V, 3)).astype(np.float32)
    joints = rng.integers(0, J, size=(V, 4))
    w = rng.random((V, 4)).astype(np.float32)
    w /= w.sum(axis=1, keepdims=True)
    skin = rng.normal(size=(J, 12)).astype(np.float32)
    out = np.empty_like(pos)
    n = 2000
    pl, jl, wl, sl = pos[:n].tolist(), joints[:n].tolist(), w[:n].tolist(), skin.tolist()

    def naive() -> None:
        for v in range(n):
            x, y, z = pl[v]
            acc = [0.0, 0.0, 0.0]
            for j, wt in zip(jl[v], wl[v], strict=True):
                m = sl[j]
                for r in range(3):
                    acc[r] += wt * (m[4 * r] * x + m[4 * r + 1] * y + m[4 * r + 2] * z + m[4 * r + 3])

    t_naive = median_seconds(naive, 3, warm_up=True) * V / n
    m34 = skin.reshape(J, 3, 4)

    def plain() -> None:
        blended = np.einsum("vk,vkij->vij", w, m34[joints])
        np.einsum("vij,vj->vi", blended[:, :, :3], pos, out=out)
        out[...] += blended[:, :, 3]

    t_plain = median_seconds(plain, max(3, repeat // 3), warm_up=True)
    floor = read_floor(V * 48, repeat)  # positions, joints, weights in, positions out
    print(f"-- linear blend skinning V={V} J={J} k=4")
    row("naive Python (scaled from 2000 vertices)", t_naive, None, floor, f"{V / t_naive / 1e6:.2f} Mverts/s")
    row("plain numpy: gather matrices + einsum", t_plain, t_naive, floor, f"{V / t_plain / 1e6:.1f} Mverts/s")
    cases: list[tuple[str, Callable[[], object], str]] = []
    k = SkinKernel(joints, w, J, backend="numpy")
    cases.append(("arfsec numpy (CSR blend + block-diagonal apply)", lambda: k.apply(skin, pos, out), "numpy"))
    if numba_available():
        from arfsec.animate import _numba_kernels

        j32n = np.ascontiguousarray(joints, dtype=np.int32)
        # The prange build runs last (`bench_parallel`): its OpenMP threads spin after each
        # call and would slow every single-threaded kernel measured after it.
        for build in ("serial",):
            kern = _numba_kernels.KERNELS[build]
            _numba_kernels.warm_up(kern)
            cases.append((f"arfsec numba {build} (fused, optional extra)",
                          lambda kern=kern: kern(j32n, w, skin, pos, out), f"numba-{build}"))
    else:
        print("arfsec numba: not installed (pip install arfsec[fast])")
    c = c_anchor()
    if c is not None:
        j32 = np.ascontiguousarray(joints, dtype=np.int32)
        cases.append(("C anchor: gcc -O3 -march=native, 1 thread", lambda: c(j32, w, skin, pos, out), "c"))
    # Interleaved rounds, so every kernel sees the same machine load; median per kernel.
    samples: dict[str, list[float]] = {key: [] for _, _, key in cases}
    for _, fn, _ in cases:
        fn()
    for _ in range(repeat):
        for _, fn, key in cases:
            t0 = time.perf_counter()
            fn()
            samples[key].append(time.perf_counter() - t0)
    med = {key: statistics.median(v) for key, v in samples.items()}
    for label, _, key in cases:
        t = med[key]
        extra = f"{V / t / 1e6:.1f} Mverts/s"
        if "c" in med and key != "c":
            extra += f", {med['c'] / t:.2f}x the C loop"
        if key == "numpy":
            extra += ", target >= 30" + (" PASS" if V / t >= 30e6 else " MISS")
        row(label, t, t_naive, floor, extra)


def bench_hierarchy(J: int, repeat: int) -> None:
    from arfsec.sample.skeleton import humanoid_joints

    rng = np.random.default_rng(2)
    joints = humanoid_joints(J)  # 65 body joints and flat face joints: 12 levels, as in PERF.md section 3
    names = [j.name for j in joints]
    parents = [names.index(j.parent) if j.parent else -1 for j in joints]
    local = compose_trs([j.offset for j in joints], rng.normal(size=(J, 4)))
    ibm = np.linalg.inv(global_transforms(local, parents))
    solver = PoseSolver(parents, local, None, ibm)

    def loop() -> None:
        g = np.empty_like(local)
        for j in range(J):
            g[j] = local[j] if parents[j] < 0 else g[parents[j]] @ local[j]
        g @ ibm

    t_loop = median_seconds(loop, repeat, warm_up=True)
    t = median_seconds(solver.solve, repeat, warm_up=True)
    print(f"-- humanoid skeleton J={J} ({len(solver.levels)} levels): globals + skin matrices")
    row("plain numpy: loop over joints", t_loop, None, None)
    row("arfsec PoseSolver (batched per depth level)", t, t_loop, None, "target <= 0.12 ms"
        + (" PASS" if t <= 0.12e-3 else " MISS"))


def _frame_loop(animator: Any, parser: Any, frames: list[bytes]) -> Callable[[], None]:
    """One frame: feed its bytes to the live parser, apply the units, deform."""
    state = {"i": 0}

    def one_frame() -> None:
        i = state["i"]
        for u in parser.feed(frames[i % len(frames)]):
            animator.apply(u)
        animator.frame(i)
        state["i"] = i + 1

    return one_frame


def bench_avatar_frame(vertices: int, repeat: int) -> None:
    from arfsec.animate.frameworks import ARKIT_URN
    from arfsec.animator import Animator
    from arfsec.avatar import Avatar
    from arfsec.sample.build import SampleOptions, generate_sample
    from arfsec.stream import BlendshapeUnit, ConfigUnit, JointUnit, LiveParser, encode_unit

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "a.arf"
        generate_sample(path, SampleOptions(vertices=vertices))
        avatar = Avatar.load(path)
    rng = np.random.default_rng(3)
    J = avatar.skeletons[0].joint_count
    frames = []
    for f in range(60):
        mats = np.repeat(np.eye(4, dtype=np.float32)[None], J, axis=0)
        mats[:, :3, 3] = avatar.skeletons[0].rest_local[:, :3, 3]
        frames.append(encode_unit(BlendshapeUnit(f, 0, np.arange(52), rng.random(52).astype(np.float32) * 0.5))
                      + encode_unit(JointUnit(f, 0, np.arange(J), mats.reshape(J, 16))))
    for backend in ("numpy", "numba") if numba_available() else ("numpy",):
        animator = Animator(avatar, backend=backend)  # type: ignore[arg-type]
        parser = LiveParser(constraints=animator.constraints())
        for u in parser.feed(encode_unit(ConfigUnit(0, ARKIT_URN, 30.0))):
            animator.apply(u)
        t = median_seconds(_frame_loop(animator, parser, frames), repeat, warm_up=True)
        label = f"sample avatar frame ({avatar.meshes[0].vertex_count} v, 52 shapes, {J} joints) {backend}"
        row(label, t, None, None, "decode+blend+pose+skin+landmarks, target <= 1.5 ms"
            + (" PASS" if t <= 1.5e-3 else " MISS"))


def bench_parallel(V: int, J: int, repeat: int) -> None:
    """numba's prange build against its serial one, interleaved, after every other row."""
    if not numba_available():
        return
    from arfsec.animate import _numba_kernels

    rng = np.random.default_rng(1)
    pos = rng.normal(size=(V, 3)).astype(np.float32)
    joints = rng.integers(0, J, size=(V, 4)).astype(np.int32)
    w = rng.random((V, 4)).astype(np.float32)
    w /= w.sum(axis=1, keepdims=True)
    skin = rng.normal(size=(J, 12)).astype(np.float32)
    out = np.empty_like(pos)
    samples: dict[str, list[float]] = {"serial": [], "parallel": []}
    for build in samples:
        _numba_kernels.warm_up(_numba_kernels.KERNELS[build])
    for _ in range(repeat):
        for build, times in samples.items():
            kern = _numba_kernels.KERNELS[build]
            t0 = time.perf_counter()
            kern(joints, w, skin, pos, out)
            times.append(time.perf_counter() - t0)
    ser, par = statistics.median(samples["serial"]), statistics.median(samples["parallel"])
    print(f"-- numba builds V={V} J={J} k=4 (interleaved, measured last)")
    row("arfsec numba serial", ser, None, None, f"{V / ser / 1e6:.1f} Mverts/s")
    row("arfsec numba parallel (prange)", par, None, None, f"{V / par / 1e6:.1f} Mverts/s, {ser / par:.2f}x serial")


def bench_cli(vertices: int, repeat: int) -> None:
    """`arf animate` from a fresh process against the same request in this process."""
    import json
    import os
    import subprocess
    import sys

    from arfsec.playback import AnimateRequest, run_animation
    from arfsec.sample.build import SampleOptions, generate_sample
    from arfsec.sample.motion import body_track
    from arfsec.sample.skeleton import humanoid_joints

    backends = ["numpy"] + (["numba"] if numba_available() else []) + ["auto"]
    env = {k: v for k, v in os.environ.items() if k not in ("ARFSEC_BACKEND", "ARFSEC_NUMBA_PARALLEL")}
    print(f"-- arf animate, sample avatar ({vertices} vertices), whole process vs in-process, "
          f"medians of {repeat}, the two alternating round by round")
    print(f"{'frames':>6} {'backend':8} {'chose':6} {'CLI s':>7} {'in-proc s':>9} {'CLI fps':>8} "
          f"{'in-proc fps':>11} {'CLI/in-proc':>11}")
    with tempfile.TemporaryDirectory() as tmp:
        pkg = Path(tmp) / "a.arf"
        generate_sample(pkg, SampleOptions(vertices=vertices))
        for frames, seconds in ((181, (2.0, 4.0)), (1000, (11.1, 22.2))):
            track = Path(tmp) / f"body{frames}.aau"
            track.write_bytes(body_track(humanoid_joints(65), "urn:mpeg:avatar:animation:body:2024",
                                         seconds=seconds).data)
            out = Path(tmp) / "out.npz"
            for backend in backends:
                cmd = [sys.executable, "-m", "arfsec", "animate", str(pkg), str(track), "-o", str(out),
                       "--backend", backend, "--json"]
                chose: list[str] = []

                def cli(cmd: list[str] = cmd, chose: list[str] = chose) -> None:
                    res = subprocess.run(cmd, capture_output=True, check=True, env=env)
                    chose.append(json.loads(res.stdout)["backend"])

                req = AnimateRequest(pkg, str(track), out, backend=backend)  # type: ignore[arg-type]
                # Alternating round by round, so a change in the machine's load moves both alike;
                # the in-process case's warm-up call is what a notebook has after its first call.
                # Each writes a new file, the last one's removed untimed (see `interleaved`).
                times, ratios = interleaved({"in-proc": lambda req=req: run_animation(req), "cli": cli}, repeat,
                                            before=lambda out=out: out.unlink(missing_ok=True))
                t_cli, t_in = times["cli"], times["in-proc"]
                ratio = 1 / ratios["cli"]
                verdict = ""
                if frames == 1000 and backend == "auto":
                    verdict = ", target >= 0.8" + (" PASS" if ratio >= 0.8 else " MISS")
                print(f"{frames:6d} {backend:8} {chose[-1]:6} {t_cli:7.2f} {t_in:9.2f} {frames / t_cli:8.0f} "
                      f"{frames / t_in:11.0f} {ratio:10.2f}x{verdict}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scale", type=float, default=1.0, help="multiply every size by this (e.g. 0.1 for a quick run)")
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--cli", action="store_true", help="also time arf animate, CLI vs in-process (issue 15)")
    ap.add_argument("--only-cli", action="store_true", help="only the arf animate rows")
    ap.add_argument("--cli-repeat", type=int, default=5)
    args = ap.parse_args()
    s = args.scale
    if args.only_cli:
        bench_cli(max(1000, int(30_000 * s)), args.cli_repeat)
        return
    print("floor column: time of one sdot pass over the bytes the kernel must touch, measured here, / the kernel time"
          " (1.00 = at that bandwidth; above 1 = faster than a plain streaming read)")
    print(f"{'case':<44} {'median':>13} {'vs naive':>9} {'floor':>6}")
    for K in (52, 70):
        bench_blend(int(30_000 * s), K, args.repeat)
    for V in (50_000, 100_000):
        bench_skin(int(V * s), 100, args.repeat)
    bench_hierarchy(100, args.repeat)
    bench_avatar_frame(max(1000, int(30_000 * s)), args.repeat)
    if args.cli:
        bench_cli(max(1000, int(30_000 * s)), args.cli_repeat)
    for V in (50_000, 100_000):
        bench_parallel(int(V * s), 100, args.repeat)


if __name__ == "__main__":
    main()
