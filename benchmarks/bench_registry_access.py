"""What access control costs on the embedded registry, in one run (issue 14):

1. a 1 MiB entry download of a gated package by a licensed account (token check, visibility,
   policy `download`, licence look-up) against the same download of a public package with no
   token, as a ratio of medians (interleaved, so a loaded machine slows both alike);
2. the key-release round trip (policy `get-key`, licence, unwrap, HPKE re-wrap, audit line):
   median and p99 on loopback;
3. licence checks under concurrency: `--threads` clients asking for the gated version object
   for `--seconds` seconds: requests per second, errors, p99.

    .venv/bin/python benchmarks/bench_registry_access.py [--requests 200] [--seconds 30] [--threads 16]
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
    ap.add_argument("--threads", type=int, default=16)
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
            _concurrent(reg.url, bob, args.seconds, args.threads)
        finally:
            reg.stop()
    print("(machine shared with other jobs: compare ratios, not absolute times)")


def _kids(path: Path) -> list[str]:
    from arfsec import Package

    with Package.open(path) as pkg:
        return [c.kid for c in (pkg.document.structure.protectionConfigurations or [])]


def _concurrent(url: str, token: str, seconds: float, threads: int) -> None:
    stop = time.monotonic() + seconds
    lat: list[float] = []
    errors = [0]
    lock = threading.Lock()

    def worker() -> None:
        with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {token}"}, timeout=30) as c:
            while time.monotonic() < stop:
                t0 = time.perf_counter()
                try:
                    ok = c.get("/api/v1/packages/bench/gated/1.0.0").status_code == 200
                except httpx.HTTPError:
                    ok = False
                dt = time.perf_counter() - t0
                with lock:
                    lat.append(dt)
                    errors[0] += 0 if ok else 1

    ts = [threading.Thread(target=worker) for _ in range(threads)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    print(f"licence checks: {threads} clients for {seconds:.0f} s: {len(lat) / seconds:.0f} requests/s, "
          f"{errors[0]} errors, p99 {_p(lat, 0.99) * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
