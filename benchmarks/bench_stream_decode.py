"""AAU stream decode speed: naive struct-per-field vs the reference decoder vs the batch decoder.

Targets (PERF.md section 11.4, this 2-core machine): batch decode of a homogeneous run
>= 5 M entries/s; of a mixed stream >= 0.35 M units/s; live per-unit decode <= 10 us. The
naive baseline is timed in the same run (PERF.md: compare against a baseline from the same job),
over a prefix of each stream so it stays within seconds; its rate is what is compared.

Streams, built here with the arfsec encoder (ARF.md section 7 layout):
- homogeneous: one CONFIG, then N blendshape units of 52 entries (one unit per frame);
- mixed: blendshape (52) / joint (65, row-major 4x4) / landmark (68, 3-D) interleaved frame by
  frame, N units in all;
- mixed-irregular: the same units in a shuffled kind order (per-track times still sorted), which
  defeats the walk's periodic fast path and measures the per-unit header walk.

Live decode (issue 15: <= 5 us per unit): every unit fed in its own chunk, the fast path against
the reference reader (`LiveParser.fast = False`, the path every unit took before) in the same
run, interleaved, median of `--repeat` (at least 5) runs of CPU time per unit (process time: on
a shared machine wall time mostly measures the other jobs), with and without avatar constraints.

Scaling (issue 15: linear in units): `decode_track` per-unit cost at 10k, 100k and 1M units of
a mixed stream of small units (8 blendshapes, 2 joints, 4 landmarks: 93 MB at 1M, under the
256 MiB budget), and `to_units` at 10k, 100k and 200k (a million unit objects would pass the
budget), each as a ratio to the 10k cost. `decode_track`'s CPU time is also split into user and
kernel time: at 1M units the kernel's first-touch faults of ~100 MB of fresh output arrays are
most of what the total grows by, while the decoder's own (user) time stays near linear.

Usage: python benchmarks/bench_stream_decode.py [--units N] [--repeat R] [--check] [--no-scaling]
"""

from __future__ import annotations

import argparse
import functools
import resource
import statistics
import struct
import sys
import time
from typing import Any

import numpy as np
from _timing import machine_speed, median_seconds, split_units  # benchmarks run as scripts from this directory

from arfsec.stream import (
    BlendshapeUnit,
    ConfigUnit,
    JointUnit,
    LandmarkUnit,
    LiveParser,
    StreamConstraints,
    Unit,
    decode_stream,
    decode_track,
    encode_stream,
)

N_BLEND, N_JOINT, N_LANDMARK = 52, 65, 68
TARGET_HOMOGENEOUS_ENTRIES = 5e6
TARGET_MIXED_UNITS = 0.35e6
TARGET_LIVE_US = 5.0


# --- stream builders ----------------------------------------------------------------------------
def _blend(rng: np.random.Generator, t: int) -> BlendshapeUnit:
    return BlendshapeUnit(t, 0, np.arange(N_BLEND), rng.random(N_BLEND, dtype=np.float32))


def _joint(rng: np.random.Generator, t: int) -> JointUnit:
    m = np.tile(np.eye(4, dtype=np.float32).reshape(16), (N_JOINT, 1))
    m[:, 3] = rng.random(N_JOINT, dtype=np.float32)
    return JointUnit(t, 0, np.arange(N_JOINT), m)


def _landmark(rng: np.random.Generator, t: int) -> LandmarkUnit:
    return LandmarkUnit(t, 0, True, np.arange(N_LANDMARK), rng.random((N_LANDMARK, 3), dtype=np.float32))


def build_streams(n: int) -> dict[str, tuple[bytes, int, int]]:
    """name -> (bytes, units excluding CONFIG, entries)."""
    rng = np.random.default_rng(0)
    config = ConfigUnit(0, "urn:mpeg:avatar:animation:face:2024", 90.0)
    homog: list[Unit] = [config, *(_blend(rng, t) for t in range(n))]
    makers = (_blend, _joint, _landmark)
    mixed: list[Unit] = [config]
    mixed += [makers[k % 3](rng, k // 3) for k in range(n)]
    # Shuffle the kind order inside windows of frames; each track keeps its own order.
    order = np.arange(n)
    for start in range(0, n, 30):
        rng.shuffle(order[start : start + 30])
    per_kind: dict[type, list[Unit]] = {}
    for u in mixed[1:]:
        per_kind.setdefault(type(u), []).append(u)
    kinds = [type(mixed[1 + i]) for i in order]
    cursor = {k: iter(v) for k, v in per_kind.items()}
    irregular: list[Unit] = [config] + [next(cursor[k]) for k in kinds]
    out = {}
    for name, units in (("homogeneous", homog), ("mixed", mixed), ("mixed-irregular", irregular)):
        entries = sum(getattr(u, "count", 0) for u in units)
        out[name] = (encode_stream(units), len(units) - 1, entries)
    return out


# --- naive baseline: one struct call per field -----------------------------------------------------
def naive_decode(buf: bytes, max_units: int) -> tuple[dict[int, list[Any]], int, int, int]:
    """Decode up to `max_units` units field by field; returns columns, units, entries, bytes."""
    u8 = struct.Struct(">B").unpack_from
    u16 = struct.Struct(">H").unpack_from
    u32 = struct.Struct(">I").unpack_from
    f32 = struct.Struct(">f").unpack_from
    cols: dict[int, list[Any]] = {1: [], 2: [], 3: []}
    pos = units = entries = 0
    while pos < len(buf) and units <= max_units:
        (h,) = u8(buf, pos)
        (length,) = u32(buf, pos + 1)
        code = h >> 1
        p = pos + 5
        if code == 0:
            (plen,) = u8(buf, p + 4)
            (_timescale,) = f32(buf, p + 5 + plen)
        else:
            (ts,) = u32(buf, p)
            (sid,) = u16(buf, p + 4)
            (_flags,) = u8(buf, p + 6)
            (cm1,) = u16(buf, p + 7)
            q = p + 9
            idx, vals = [], []
            for _ in range(cm1 + 1):
                (i,) = u16(buf, q)
                q += 2
                if code == 1:
                    (w,) = f32(buf, q)
                    q += 4
                    vals.append(w)
                elif code == 2:
                    vals.append([f32(buf, q + 4 * k)[0] for k in range(16)])
                    q += 64
                else:
                    vals.append([f32(buf, q + 4 * k)[0] for k in range(3)])
                    q += 12
                idx.append(i)
            cols[code].append((ts, sid, idx, vals))
            entries += cm1 + 1
            units += 1
        pos += 5 + length
    arrays = {
        code: [np.array([r[2] for r in rows], np.uint16), np.array([r[3] for r in rows], np.float32)]
        for code, rows in cols.items()
        if rows
    }
    return arrays, units, entries, pos


# --- timing -------------------------------------------------------------------------------------
def live_latency_us(data: bytes, n: int) -> float:
    """Median per-unit time when every unit arrives in its own chunk (the 60-90 Hz live case)."""
    p = LiveParser()
    config, chunks = _unit_chunks(data, n)
    p.feed(config)
    t0 = time.perf_counter()
    for c in chunks:
        p.feed(c)
    return (time.perf_counter() - t0) / len(chunks) * 1e6


def _unit_chunks(data: bytes, n: int) -> tuple[bytes, list[bytes]]:
    config, *units = split_units(data)
    return config, units[:n]


def live_cpu_us(data: bytes, n: int, fast: bool, constraints: StreamConstraints | None) -> float:
    """CPU time per unit, every unit in its own chunk, on the fast path or the reference one."""
    config, chunks = _unit_chunks(data, n)
    p = LiveParser(constraints)
    p.fast = fast
    p.feed(config)
    t0 = time.process_time()
    for c in chunks:
        p.feed(c)
    return (time.process_time() - t0) / len(chunks) * 1e6


def live_table(streams: dict[str, tuple[bytes, int, int]], n: int, repeat: int) -> float:
    """Prints fast vs reference per unit, then the fast path per unit kind; returns the worst
    fast-path median. The minimum of the interleaved runs is printed beside each median: the
    machine's slow spells only ever add time, so the minimum is the code's own cost and the
    median what a run on a busy host sees (the verdict reads the median)."""
    cons = StreamConstraints({("blendshape", 0): N_BLEND, ("joint", 0): N_JOINT, ("landmark", 0): N_LANDMARK})
    print(f"\nlive per-unit decode, one unit per chunk, {n} units, median (min) of {repeat} (CPU us per unit)")
    print(f"{'stream':16} {'constraints':11} {'reference':>16} {'fast':>14} {'speed-up':>9}")
    worst = 0.0
    blend_runs: list[float] = []
    for name in ("homogeneous", "mixed"):
        for label, c in (("none", None), ("avatar", cons)):
            ref, fast = [], []
            for _ in range(repeat):
                ref.append(live_cpu_us(streams[name][0], n, False, c))
                fast.append(live_cpu_us(streams[name][0], n, True, c))
            r, f = statistics.median(ref), statistics.median(fast)
            worst = max(worst, f)
            if (name, label) == ("homogeneous", "avatar"):
                blend_runs = fast  # the blendshape row of the per-kind line below
            print(f"{name:16} {label:11} {r:8.2f} ({min(ref):5.2f}) {f:6.2f} ({min(fast):5.2f}) {r / f:8.2f}x")
    rng = np.random.default_rng(1)
    config = ConfigUnit(0, "urn:mpeg:avatar:animation:face:2024", 90.0)
    print(f"fast path per unit kind, avatar constraints, median (min) of {repeat}:", end="")
    print(f"  blendshape (52) {statistics.median(blend_runs):.2f} ({min(blend_runs):.2f})", end="")
    for kind, make in (("joint (65)", _joint), ("landmark (68)", _landmark)):
        data = encode_stream([config, *(make(rng, t) for t in range(n))])
        runs = [live_cpu_us(data, n, True, cons) for _ in range(repeat)]
        print(f"  {kind} {statistics.median(runs):.2f} ({min(runs):.2f})", end="")
    print(" us")
    return worst


def _small_mixed(n: int) -> bytes:
    """n small units (8 blendshapes / 2 joints / 4 landmarks) in a random kind order."""
    rng = np.random.default_rng(5)
    eye = np.tile(np.eye(4, dtype=np.float32).reshape(16), (2, 1))
    templates = [
        encode_stream([BlendshapeUnit(0, 0, np.arange(8), np.full(8, 0.5, np.float32))]),
        encode_stream([JointUnit(0, 0, np.arange(2), eye)]),
        encode_stream([LandmarkUnit(0, 0, True, np.arange(4), np.full((4, 3), 0.5, np.float32))]),
    ]
    out = bytearray(encode_stream([ConfigUnit(0, "urn:mpeg:avatar:animation:face:2024", 90.0)]))
    for k, kind in enumerate(rng.integers(0, 3, size=n)):
        unit = bytearray(templates[kind])
        struct.pack_into(">I", unit, 5, k // 3)  # per-track times stay sorted
        out += unit
    return bytes(out)


def _cpu() -> tuple[float, float]:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime, r.ru_stime


def scaling_table(repeat: int) -> None:
    print(f"\nscaling: CPU us per unit, small mixed units in random order, median of {repeat}; user and "
          "kernel split for decode_track (the kernel part is first-touch faults of the output arrays)")
    print(f"{'units':>9} {'MB':>6} {'decode_track':>13} {'vs 10k':>7} {'user':>6} {'vs 10k':>7} {'kernel':>6} "
          f"{'to_units':>9} {'vs 10k':>7}")
    base_track = base_units = base_user = 0.0
    for n in (10_000, 100_000, 1_000_000):
        data = _small_mixed(n)
        user, kernel = [], []
        for _ in range(repeat):
            u0, k0 = _cpu()
            track = decode_track(data)
            u1, k1 = _cpu()
            user.append(u1 - u0)
            kernel.append(k1 - k0)
            del track
        per_track = statistics.median(u + k for u, k in zip(user, kernel, strict=True)) / n * 1e6
        per_user, per_kernel = statistics.median(user) / n * 1e6, statistics.median(kernel) / n * 1e6
        per_units = float("nan")
        if n <= 100_000:
            track = decode_track(data)
            ut = []
            for _ in range(repeat):
                t0 = time.process_time()
                units = track.to_units()
                ut.append(time.process_time() - t0)
                del units
            per_units = statistics.median(ut) / n * 1e6
            del track
        base_track = base_track or per_track
        base_user = base_user or per_user
        base_units = base_units or per_units
        ratio_u = f"{per_units / base_units:6.2f}x" if per_units == per_units else "      -"
        units_col = f"{per_units:9.2f}" if per_units == per_units else "        -"
        print(f"{n:9d} {len(data) / 1e6:6.0f} {per_track:13.2f} {per_track / base_track:6.2f}x {per_user:6.2f} "
              f"{per_user / base_user:6.2f}x {per_kernel:6.2f} {units_col} {ratio_u}")
        del data
    n = 200_000
    data = _small_mixed(n)
    track = decode_track(data)
    ut = []
    for _ in range(repeat):
        t0 = time.process_time()
        units = track.to_units()
        ut.append(time.process_time() - t0)
        del units
    per_units = statistics.median(ut) / n * 1e6
    print(f"{n:9d} {len(data) / 1e6:6.0f} {'':>13} {'':>7} {'':>6} {'':>7} {'':>6} {per_units:9.2f} "
          f"{per_units / base_units:6.2f}x")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--units", type=int, default=100_000, help="sample units per stream")
    ap.add_argument("--repeat", type=int, default=3, help="runs per decoder (median)")
    ap.add_argument("--naive-units", type=int, default=10_000, help="prefix decoded by the baseline")
    ap.add_argument("--check", action="store_true", help="exit 1 when a target is missed")
    ap.add_argument("--no-scaling", action="store_true", help="skip the 10k / 100k / 1M scaling table")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    streams = build_streams(args.units)
    print(f"built streams in {time.perf_counter() - t0:.1f} s (numpy {np.__version__}); {machine_speed()}\n")
    header = f"{'stream':16} {'decoder':9} {'units':>8} {'MB':>7} {'time s':>8} {'M entries/s':>12}"
    header += f" {'M units/s':>10} {'MB/s':>8} {'x naive':>8}"
    print(header)
    print("-" * len(header))
    results: dict[tuple[str, str], tuple[float, float]] = {}
    for name, (data, units, entries) in streams.items():
        t = time.perf_counter()
        _, nu, ne, nb = naive_decode(data, args.naive_units)
        tn = time.perf_counter() - t
        naive_rate = ne / tn
        rows = [("naive", tn, nu, ne, nb)]
        tr = median_seconds(functools.partial(decode_stream, data), args.repeat)
        rows.append(("per-unit", tr, units, entries, len(data)))
        tb = median_seconds(functools.partial(decode_track, data), args.repeat)
        rows.append(("batch", tb, units, entries, len(data)))
        for dec, secs, nu_, ne_, nb_ in rows:
            ratio = (ne_ / secs) / naive_rate
            results[(name, dec)] = (ne_ / secs, nu_ / secs)
            print(
                f"{name:16} {dec:9} {nu_:8d} {nb_ / 1e6:7.1f} {secs:8.3f} {ne_ / secs / 1e6:12.2f}"
                f" {nu_ / secs / 1e6:10.3f} {nb_ / secs / 1e6:8.0f} {ratio:8.1f}"
            )
    live = {name: live_latency_us(streams[name][0], min(args.units, 20_000)) for name in ("homogeneous", "mixed")}
    print(f"\nlive per-unit decode, wall time: homogeneous {live['homogeneous']:.1f} us, mixed {live['mixed']:.1f} us")
    worst_live = live_table(streams, min(args.units, 20_000), max(5, args.repeat))
    if not args.no_scaling:
        scaling_table(max(5, args.repeat))

    checks = [
        ("batch homogeneous >= 5 M entries/s", results[("homogeneous", "batch")][0] >= TARGET_HOMOGENEOUS_ENTRIES),
        ("batch mixed >= 0.35 M units/s", results[("mixed", "batch")][1] >= TARGET_MIXED_UNITS),
        ("live per-unit <= 5 us (fast path, CPU median)", worst_live <= TARGET_LIVE_US),
    ]
    print()
    for label, ok in checks:
        print(f"{'PASS' if ok else 'MISS'}  {label}")
    return 1 if args.check and not all(ok for _, ok in checks) else 0


if __name__ == "__main__":
    sys.exit(main())
