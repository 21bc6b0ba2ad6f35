"""Peak memory of `arf animate` (the whole process) against the number of frames it writes.

    python benchmarks/bench_animate_memory.py [--vertices 20000] [--frames 100,1300] [--formats npz,glb]

Issue 11's target: `arf animate` of 1,300 frames of a 20k-vertex avatar peaks under 300 MiB of
RSS and within 1.2x of the same command for 100 frames (the baseline, measured in this run).
Each row runs the real CLI in a child process (`python -m arfsec animate ...`) and reads its
peak RSS from `wait4`. The body track is the sample's wave followed by a longer dance (65
joints in every frame). Holding the frames, as animate once did, would add at least
frames x V x 12 B (shown as "frames alone") to the 100-frame peak.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from arfsec.sample.build import SampleOptions, generate_sample
from arfsec.sample.motion import FPS, body_track
from arfsec.sample.skeleton import humanoid_joints

MiB = 1024 * 1024
TARGET_RSS = 300 * MiB
TARGET_RATIO = 1.2
BODY_URN = "urn:mpeg:avatar:animation:body:2024"


def track(frames: int) -> bytes:
    """`frames` frames of body motion: a 2 s wave, then dance for the rest."""
    dance = (frames - 1 - 2 * FPS) / FPS
    return body_track(humanoid_joints(65), BODY_URN, seconds=(2.0, dance)).data


def run(pkg: Path, stream: Path, out: Path) -> tuple[int, float, dict[str, object]]:
    """Peak RSS (bytes) and wall time of one `arf animate` process, and its JSON summary."""
    cmd = [sys.executable, "-m", "arfsec", "animate", str(pkg), str(stream), "-o", str(out), "--json"]
    started = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    stdout, stderr = proc.stdout.read(), proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - started
    if proc.returncode != 0:
        raise SystemExit(f"arf animate failed ({proc.returncode}): {stderr.decode()[-2000:]}")
    return usage.ru_maxrss * 1024, wall, json.loads(stdout)  # ru_maxrss is in KiB on Linux


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vertices", type=int, default=20_000)
    ap.add_argument("--frames", default="100,1300", help="baseline first")
    ap.add_argument("--formats", default="npz,glb")
    args = ap.parse_args()
    counts = [int(x) for x in args.frames.split(",")]
    formats = args.formats.split(",")
    with tempfile.TemporaryDirectory(prefix="bench-animate-") as tmp:
        root = Path(tmp)
        pkg = root / "avatar.arf"
        generate_sample(pkg, SampleOptions(vertices=args.vertices))
        streams = {}
        for n in counts:
            streams[n] = root / f"body{n}.aau"
            streams[n].write_bytes(track(n))
        print(f"arf animate, sample avatar of {args.vertices} vertices (target vertex count), body track, "
              f"whole-process peak RSS (wait4)")
        print(f"{'format':<6} {'frames':>6} {'vertices':>8} {'peak RSS':>10} {'vs first':>8} {'frames alone':>12} "
              f"{'output':>10} {'wall':>7}")
        ok = True
        for fmt in formats:
            base = None
            for n in counts:
                out = root / f"out{n}.{fmt}"
                rss, wall, summary = run(pkg, streams[n], out)
                if summary["frames"] != n:
                    raise SystemExit(f"expected {n} frames, animate wrote {summary['frames']}")
                v = int(summary["vertices"])  # type: ignore[call-overload]
                base = base or rss
                ratio = rss / base
                print(f"{fmt:<6} {n:>6} {v:>8} {rss / MiB:>8.1f} M {ratio:>7.2f}x {n * v * 12 / MiB:>10.1f} M "
                      f"{out.stat().st_size / MiB:>8.1f} M {wall:>6.1f}s")
                if n == counts[-1]:
                    ok &= rss < TARGET_RSS and ratio <= TARGET_RATIO
                out.unlink()
        print(f"target: {counts[-1]} frames under {TARGET_RSS // MiB} MiB and within {TARGET_RATIO}x of "
              f"{counts[0]} frames: {'met' if ok else 'NOT met'}")


if __name__ == "__main__":
    main()
