"""Registry pulls against a real `arf registry serve` (uvicorn, SQLite and files) on loopback.

Two measurements, in one run:

  (a) partial pull of one LOD of a `--size-mib` MiB signed sample avatar: the bytes the client
      transferred for the package (HTTP Range) against the baseline that LOD's entries + central
      directory + arf.json + envelope (their stored sizes in the same file). Target <= 1.2x.
      TUF metadata bytes are reported beside it.
  (b) `--clients` concurrent clients, each with its own trusted TUF state, pulling a small
      package whole (TUF refresh, download, length + sha256, signatures) in a loop for
      `--seconds` s: errors (target 0), pulls/s, p50 and p99 latency.

    .venv/bin/python benchmarks/bench_registry_pull.py                  # 256 MiB, 50 clients, 30 s
    .venv/bin/python benchmarks/bench_registry_pull.py --size-mib 32 --clients 8 --seconds 5
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
from rich.console import Console
from rich.table import Table

PASS = b"bench passphrase"
ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_server(data: Path) -> tuple[subprocess.Popen[bytes], str, str, Path]:
    arf = [sys.executable, "-m", "arfsec"]
    init = subprocess.run([*arf, "registry", "init", "--data", str(data), "--json"], check=True,
                          capture_output=True)
    info = json.loads(init.stdout)
    port = free_port()
    proc = subprocess.Popen([*arf, "registry", "serve", "--data", str(data), "--port", str(port),
                             "--log-level", "warning"], stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    for _ in range(600):
        try:
            if httpx.get(url + "/api/v1/registry", timeout=1).status_code == 200:
                return proc, url, info["adminToken"], Path(info["root"])
        except httpx.HTTPError:
            time.sleep(0.1)
    proc.kill()
    raise SystemExit("the registry did not start")


def make_package(path: Path, size_mib: int, name: str, key: object, registry_key: object | None = None) -> None:
    from arfsec.sample.build import SampleOptions, generate_sample
    from arfsec.security.sign import sign_package

    vertices = max(1000, int(size_mib / 211 * 100_000))  # 100k vertices make ~211 MiB
    generate_sample(path, SampleOptions(vertices=vertices, seed=9))
    sign_package(path, key, name=name, version="1.0.0")  # type: ignore[arg-type]


def baseline_bytes(url: str, entries: list[str]) -> tuple[int, int]:
    """(LOD entries + central directory + arf.json + envelope, whole file) of the published bytes."""
    from arfsec.client.range_file import HttpRangeFile
    from arfsec.container import ZipReader
    from arfsec.security.dsse import ENVELOPE_PATH

    with HttpRangeFile(url) as f, ZipReader(f) as r:  # type: ignore[arg-type]
        _, cd_size = r.central_directory
        names = {*entries, "arf.json", ENVELOPE_PATH}
        return cd_size + sum(r.info(n).compressed_size for n in names), f.size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size-mib", type=int, default=256)
    ap.add_argument("--lod", default="low_quality")
    ap.add_argument("--clients", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--small-mib", type=int, default=4, help="size of the package the concurrent clients pull")
    args = ap.parse_args()
    console = Console()
    work = Path(tempfile.mkdtemp(prefix="bench-registry-"))
    os.environ["ARFSEC_HOME"] = str(work / "home")
    proc = None
    try:
        from arfsec.client.pull import pull_package
        from arfsec.client.registry import RegistryClient
        from arfsec.client.session import Session, login
        from arfsec.security.keys import PrivateKey

        proc, url, token, root = start_server(work / "data")
        record, _ = login(url, token, PASS, root=root.read_bytes())
        alice = PrivateKey.generate("ed25519")
        big, small = work / "big.arf", work / "small.arf"
        console.print(f"building a {args.size_mib} MiB and a {args.small_mib} MiB signed sample ...")
        make_package(big, args.size_mib, "bench/big", alice)
        make_package(small, args.small_mib, "bench/small", alice)
        with RegistryClient(url, token=token) as api:
            api.register_key("bench", alice.public_key.to_pem().decode())
            t0 = time.perf_counter()
            api.publish(big, name="bench/big", version="1.0.0")
            publish_s = time.perf_counter() - t0
            api.publish(small, name="bench/small", version="1.0.0")

        # (a) partial pull of one LOD
        with Session.open(url, lambda: PASS) as s:
            target = s.index.target("bench/big", "1.0.0")
            key = next(k for k in target.lods if k.endswith("/" + args.lod))
            entries = list(target.lods[key]["entries"])
            t0 = time.perf_counter()
            res = pull_package(s.api, s.index, "bench/big", "1.0.0", work / "part.arf", lod=args.lod)
            partial_s = time.perf_counter() - t0
            tuf_bytes = s.index.fetcher.bytes_received
            base, whole_size = baseline_bytes(s.index.target_url(target), entries)
        ratio = res.bytes_transferred / base
        t = Table(title=f"partial pull of {key} from a {whole_size / 2**20:.0f} MiB package")
        for col in ("package bytes transferred", "baseline (LOD + CD + arf.json + envelope)", "ratio (target <= 1.2)",
                    "Range requests", "TUF metadata bytes", "time"):
            t.add_column(col, justify="right")
        t.add_row(f"{res.bytes_transferred:,}", f"{base:,}", f"{ratio:.3f}", str(res.requests), f"{tuf_bytes:,}",
                  f"{partial_s:.2f} s")
        console.print(t)
        console.print(f"(publish of the {args.size_mib} MiB package: {publish_s:.1f} s)")

        # (b) concurrent whole pulls
        template = work / "home" / "registries" / record.directory.name / "tuf"
        latencies: list[float] = []
        errors: list[str] = []
        lock = threading.Lock()
        stop = time.monotonic() + args.seconds

        def client(i: int) -> None:
            from arfsec.client.trusted_index import TrustedIndex

            tuf = work / f"c{i}" / "tuf"
            shutil.copytree(template, tuf, symlinks=True)
            with RegistryClient(url) as api:
                n = 0
                while time.monotonic() < stop:
                    t0 = time.perf_counter()
                    try:
                        ix = TrustedIndex(tuf, record.metadata_url, record.targets_url)
                        try:
                            pull_package(api, ix, "bench/small", "1.0.0", work / f"c{i}" / "out.arf")
                        finally:
                            ix.fetcher.close()
                        dt = time.perf_counter() - t0
                        with lock:
                            latencies.append(dt)
                    except Exception as e:
                        with lock:
                            errors.append(f"{type(e).__name__}: {e}")
                    n += 1

        threads = [threading.Thread(target=client, args=(i,)) for i in range(args.clients)]
        t0 = time.perf_counter()
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        wall = time.perf_counter() - t0
        lat = sorted(latencies)

        def p(q: float) -> float:
            return lat[min(len(lat) - 1, int(q * len(lat)))] if lat else float("nan")

        t = Table(title=f"{args.clients} concurrent clients pulling bench/small "
                        f"({small.stat().st_size / 2**20:.1f} MiB) for {args.seconds:.0f} s")
        for col in ("pulls", "errors (target 0)", "pulls/s", "p50", "p99", "max"):
            t.add_column(col, justify="right")
        t.add_row(str(len(lat)), str(len(errors)), f"{len(lat) / wall:.1f}", f"{p(0.5) * 1000:.0f} ms",
                  f"{p(0.99) * 1000:.0f} ms", f"{(lat[-1] if lat else 0) * 1000:.0f} ms")
        console.print(t)
        if latencies:
            console.print(f"(mean {statistics.mean(latencies) * 1000:.0f} ms)")
        for e in sorted(set(errors))[:5]:
            console.print(f"[red]error[/]: {e}")
    finally:
        if proc is not None:
            proc.terminate()
            proc.wait(timeout=30)
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
