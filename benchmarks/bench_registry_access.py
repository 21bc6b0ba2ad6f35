"""What access control costs on the embedded registry, in one run (issue 14):

1. a 1 MiB entry download of a gated package by a licensed account (token check, visibility,
   policy `download`, licence look-up) against the same download of a public package with no
   token, as a ratio of medians (interleaved, so a loaded machine slows both alike);
2. the key-release round trip (policy `get-key`, licence, unwrap, HPKE re-wrap, audit line):
   median and p99 on loopback;
3. licence checks at a fixed rate (the issue's "200 concurrent licence checks per second held for
   30 s with no error"): `--rate` requests/s spread over `--clients` concurrent clients for
   `--seconds`; achieved rate, errors, p50/p99 from each request's due time (`_fixed_rate`).

    .venv/bin/python benchmarks/bench_registry_access.py [--requests 200] [--rate 200] [--seconds 30]
        [--clients 32]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import threading
import time
from pathlib import Path

import httpx
from bench_registry_support import Registry  # type: ignore[import-not-found]

MiB = 1 << 20


def _package(tmp: Path, key, name: str, release_pem: str | None, key_uri: str | None) -> Path:
    from arfsec.container import ZipReader, ZipWriter, canonical_order
    from arfsec.sample.build import SampleOptions, generate_sample
    from arfsec.security import load_public_key, sign_package
    from arfsec.security.package_protect import protect_package

    sample = tmp / f"{name.replace('/', '_')}.sample.arf"
    generate_sample(sample, SampleOptions(vertices=600, blendshapes=2, seed=3))
    out = tmp / f"{name.replace('/', '_')}.arf"
    with ZipReader(sample) as r, out.open("wb") as f:
        w = ZipWriter(f)
        for n in canonical_order([*r.names(), "data/payload.bin"]):
            w.add(n, os.urandom(MiB) if n == "data/payload.bin" else r.read(n), compress=False)
        w.close()
    if release_pem is not None:
        protect_package(out, None, "lod:high_quality", recipients=[load_public_key(release_pem.encode())],
                        key_uri=key_uri).keys.wipe()
    sign_package(out, key, name=name, version="1.0.0")
    return out


def _publish(reg: Registry, path: Path, name: str, visibility: str) -> dict:
    data = path.read_bytes()
    with reg.client() as c:
        r = c.post("/api/v1/uploads", json={"name": name, "version": "1.0.0", "size": len(data)})
        loc = r.json()["location"]
        c.patch(loc, content=data, headers={"Content-Range": f"bytes 0-{len(data) - 1}/{len(data)}"})
        import hashlib

        r = c.put(loc, params={"digest": f"sha256:{hashlib.sha256(data).hexdigest()}", "visibility": visibility})
        assert r.status_code == 201, r.text
        return r.json()


def _p(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--requests", type=int, default=200)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rate", type=float, default=200.0, help="licence checks per second")
    ap.add_argument("--clients", type=int, default=32, help="concurrent clients sharing the rate")
    args = ap.parse_args()
    from arfsec.security import PrivateKey

    key = PrivateKey.generate("ed25519")
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        reg = Registry(tmp, bin_bits=4, extra=("--rate-per-address", "10000000", "--rate-per-token", "10000000"))
        reg.start()
        try:
            reg.register(key)
            with reg.client() as c:
                info = c.get("/api/v1/registry").json()["keyRelease"]
                bob = c.post("/api/v1/users", json={"name": "bob"}).json()["token"]
            _publish(reg, _package(tmp, key, "bench/public", None, None), "bench/public", "public")
            gated = _package(tmp, key, "bench/gated", info["publicKeyPem"], reg.url + info["endpoint"])
            _publish(reg, gated, "bench/gated", "gated")
            with reg.client() as c:
                c.post("/api/v1/access/bench/gated/members", json={"user": "bob", "role": "allow"})
            bc = httpx.Client(base_url=reg.url, headers={"Authorization": f"Bearer {bob}"}, timeout=60)
            bc.post("/api/v1/packages/bench/gated/1.0.0/licences", json={"days": 1}).raise_for_status()
            with reg.client() as c:  # bob off the allow list: only the licence lets him in
                c.delete("/api/v1/access/bench/gated/members/allow/bob")
            device = PrivateKey.generate("x25519")
            bc.post("/api/v1/keys", json={"name": "d", "publicKeyPem": device.public_key.to_pem().decode()})
            anon = httpx.Client(base_url=reg.url, timeout=60)
            entry = "/api/v1/packages/bench/{}/1.0.0/entries/data/payload.bin"
            public_t, gated_t = [], []
            for _ in range(args.requests):
                for client, which, out in ((anon, "public", public_t), (bc, "gated", gated_t)):
                    t0 = time.perf_counter()
                    r = client.get(entry.format(which))
                    out.append(time.perf_counter() - t0)
                    assert r.status_code == 200 and len(r.content) == MiB, r.text[:200]
            pm, gm = statistics.median(public_t), statistics.median(gated_t)
            print(f"1 MiB entry: public {pm * 1e3:.2f} ms, gated+licence {gm * 1e3:.2f} ms (medians of "
                  f"{args.requests}); ratio {gm / pm:.2f}")
            kids = sorted({k for k in _kids(gated)})
            times = []
            for _ in range(args.requests):
                t0 = time.perf_counter()
                r = bc.post("/api/v1/key-release", json={"name": "bench/gated", "version": "1.0.0", "kids": kids,
                                                         "recipient": device.keyid})
                times.append(time.perf_counter() - t0)
                assert r.status_code == 200 and len(r.json()["keys"]) == len(kids), r.text[:200]
            print(f"key release ({len(kids)} kids): median {statistics.median(times) * 1e3:.2f} ms, "
                  f"p99 {_p(times, 0.99) * 1e3:.2f} ms")
            assert reg.proc is not None
            _fixed_rate(reg.url, bob, args.rate, args.seconds, args.clients, reg.proc.pid)
        finally:
            reg.stop()
    print("(machine shared with other jobs: compare ratios, not absolute times)")


def _kids(path: Path) -> list[str]:
    from arfsec import Package

    with Package.open(path) as pkg:
        return [c.kid for c in (pkg.document.structure.protectionConfigurations or [])]


def _cpu_seconds(pid: int) -> float | None:
    """utime + stime of a process (Linux /proc), to say where a missed rate went."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def _fixed_rate(url: str, token: str, rate: float, seconds: float, clients: int, server_pid: int) -> bool:
    """Licence checks at a fixed rate: request i is due at start + i/rate, handed round-robin to
    `clients` threads each with its own keep-alive connection. Each is the licensed account's
    `GET .../download` with `Range: bytes=0-0` (token, visibility, policy `download`, live-licence
    look-up, then one byte: 206). Latency runs from when a request was due, not when it was sent,
    so a server that falls behind shows it in p99 instead of hiding it (coordinated omission).
    Held = the achieved rate within 1% of `rate`, no error, and no request sent over 1 s late."""
    total = int(rate * seconds)
    path = "/api/v1/packages/bench/gated/1.0.0/download"
    lat: list[float] = []
    late: list[float] = []
    errors: dict[str, int] = {}
    lock = threading.Lock()
    start = time.perf_counter() + 0.5
    done_at = [start]

    def worker(k: int) -> None:
        mine_lat, mine_late, mine_err = [], [], {}
        with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {token}", "Range": "bytes=0-0"},
                          timeout=30) as c:
            for i in range(k, total, clients):
                due = start + i / rate
                wait = due - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
                sent = time.perf_counter()
                try:
                    r = c.get(path)
                    what = None if r.status_code == 206 and r.content else f"HTTP {r.status_code}"
                except httpx.HTTPError as e:
                    what = type(e).__name__
                end = time.perf_counter()
                mine_lat.append(end - due)
                mine_late.append(sent - due)
                if what:
                    mine_err[what] = mine_err.get(what, 0) + 1
        with lock:
            lat.extend(mine_lat)
            late.extend(mine_late)
            for k2, v in mine_err.items():
                errors[k2] = errors.get(k2, 0) + v
            done_at[0] = max(done_at[0], time.perf_counter())

    ts = [threading.Thread(target=worker, args=(k,)) for k in range(clients)]
    server0, client0 = _cpu_seconds(server_pid), time.process_time()
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    server1, client1 = _cpu_seconds(server_pid), time.process_time()
    achieved = len(lat) / (done_at[0] - start)
    n_err = sum(errors.values())
    held = achieved >= 0.99 * rate and n_err == 0 and max(late) < 1.0
    print(f"licence checks at {rate:.0f}/s for {seconds:.0f} s over {clients} clients: {len(lat)} requests, "
          f"achieved {achieved:.1f}/s, {n_err} errors {errors or ''}, p50 {_p(lat, 0.5) * 1e3:.1f} ms, "
          f"p99 {_p(lat, 0.99) * 1e3:.1f} ms, max {max(lat) * 1e3:.1f} ms (from due time), latest send "
          f"{max(late) * 1e3:.1f} ms behind: {'held' if held else 'NOT held'}")
    if server0 is not None and server1 is not None and lat:
        print(f"  CPU per check: server {(server1 - server0) / len(lat) * 1e3:.2f} ms, load generator "
              f"{(client1 - client0) / len(lat) * 1e3:.2f} ms (one uvicorn process; {os.cpu_count()} cores)")
    return held


if __name__ == "__main__":
    main()
