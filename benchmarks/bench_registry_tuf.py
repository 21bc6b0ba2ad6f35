"""TUF metadata bytes a client downloads, in a registry with N published versions (default 100,000).

    .venv/bin/python benchmarks/bench_registry_tuf.py [--versions 100000] [--bin-bits N]

One real package (the default sample avatar, 52 blendshapes, two LODs) is published through the
server, so its target carries the real custom field (signers, envelope sha256, both LODs' entry
lists). N - 1 further targets with the same shape (their own names and hashes) are then added to
the repository in one metadata update, with `TufRepository.add_targets` (the code a publish
runs), instead of N uploads. The server then runs as `arf registry serve`, and python-tuf's
`Updater` with a counting fetcher measures:

- a fresh client (only the initial root) refreshing and finding the real package's target:
  bytes on the wire (the server gzips metadata for clients that accept it) and decoded;
- the same client refreshing again when nothing changed.

Targets (issue 13): fresh <= 256 KiB, up to date <= 4 KiB, counted decoded (the stricter: on
the wire gzip makes them far smaller).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import httpx
from bench_registry_support import Registry, build_signed_package  # type: ignore[import-not-found]

KiB = 1024


class CountingFetcher:
    """A `tuf.ngclient.FetcherInterface` over httpx that counts wire and decoded bytes."""

    def __new__(cls, *a, **k):  # defer the tuf import until used
        from tuf.ngclient import FetcherInterface

        class _Fetcher(FetcherInterface):
            def __init__(self) -> None:
                self.client = httpx.Client(timeout=60, headers={"Accept-Encoding": "gzip"})
                self.wire = 0
                self.decoded = 0
                self.urls: list[str] = []

            def _fetch(self, url: str):
                from tuf.api.exceptions import DownloadHTTPError

                r = self.client.get(url)
                self.urls.append(url.rsplit("/", 1)[1])
                self.wire += r.num_bytes_downloaded
                if r.status_code != 200:
                    raise DownloadHTTPError(f"{url}: {r.status_code}", r.status_code)
                self.decoded += len(r.content)
                return iter([r.content])

        return _Fetcher()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--versions", type=int, default=100_000)
    ap.add_argument("--bin-bits", type=int, default=None, help="default: arf registry init's")
    args = ap.parse_args()
    from tuf.api.metadata import TargetFile
    from tuf.ngclient import Updater

    from arfsec.security import PrivateKey
    from registry import db
    from registry.keys import RepoKeys
    from registry.tufrepo import TufRepository

    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        reg = Registry(tmp, bin_bits=args.bin_bits)
        key = PrivateKey.generate("ed25519")
        pkg = tmp / "real.arf"
        from arfsec.sample.build import SampleOptions, generate_sample
        from arfsec.security import sign_package

        generate_sample(pkg, SampleOptions(seed=2))
        sign_package(pkg, key, name="bench/real", version="1.0.0")
        reg.start()
        reg.register(key)
        from bench_registry_support import upload  # type: ignore[import-not-found]

        with reg.client() as c:
            real, _s, _f = upload(c, pkg, "bench/real", "1.0.0")
        reg.stop()
        # the real target as the server wrote it, then N - 1 more of the same shape
        database = db.Database(db.sqlite_url(reg.data))
        repo = TufRepository(RepoKeys.load(reg.data / "keys"), reg.data / "tuf-marks.json")
        with database.read() as conn:
            succinct = repo.succinct(conn)
            role = succinct.get_role_for_target("bench/real/1.0.0.arf")
            latest = repo.latest(conn, role)
        assert latest is not None
        real_target = json.loads(latest[1])["signed"]["targets"]["bench/real/1.0.0.arf"]
        custom_bytes = len(json.dumps(real_target["custom"], separators=(",", ":")))
        t = time.perf_counter()
        more = []
        for i in range(args.versions - 1):
            name, version = f"owner{i % 1000:03d}/avatar{i // 1000:03d}", f"{i % 7}.{i % 13}.{i}"
            custom = json.loads(json.dumps(real_target["custom"]))
            custom["arfsec"].update(name=name, version=version)
            custom["arfsec"]["envelope"]["sha256"] = os.urandom(32).hex()
            path = f"{name}/{version}.arf"
            more.append((path, TargetFile(real_target["length"], {"sha256": os.urandom(32).hex()}, path,
                                          unrecognized_fields={"custom": custom})))
        with database.write() as conn:
            db.lock_repository(conn)
            repo.add_targets(conn, more)
        database.dispose()
        build = time.perf_counter() - t
        reg.start()
        try:
            meta, targets = tmp / "client" / "m", tmp / "client" / "t"
            meta.mkdir(parents=True)
            targets.mkdir(parents=True)
            fetcher = CountingFetcher()
            up = Updater(str(meta), reg.url + "/tuf/metadata/", str(targets), reg.url + "/tuf/targets/",
                         fetcher=fetcher, bootstrap=reg.root.read_bytes())
            up.refresh()
            info = up.get_targetinfo("bench/real/1.0.0.arf")
            assert info is not None and info.hashes["sha256"] == real["sha256"]
            fresh_wire, fresh_decoded, fresh_urls = fetcher.wire, fetcher.decoded, list(fetcher.urls)
            fetcher2 = CountingFetcher()
            up2 = Updater(str(meta), reg.url + "/tuf/metadata/", str(targets), reg.url + "/tuf/targets/",
                          fetcher=fetcher2, bootstrap=None)
            up2.refresh()
            assert up2.get_targetinfo("bench/real/1.0.0.arf") is not None
        finally:
            reg.stop()
        from registry.tufrepo import DEFAULT_BIN_BITS

        bins = 1 << (args.bin_bits if args.bin_bits is not None else DEFAULT_BIN_BITS)
        print(f"registry: {args.versions} versions in {bins} succinct bins (~{args.versions / bins:.0f} per bin); "
              f"target custom field {custom_bytes} B; metadata for the {args.versions - 1} synthetic targets "
              f"signed in {build:.1f} s")
        met = "met" if fresh_decoded <= 256 * KiB else "MISSED"
        print(f"fresh client: {fresh_wire / KiB:.1f} KiB on the wire ({fresh_decoded / KiB:.1f} KiB decoded) "
              f"for {', '.join(fresh_urls)}   [target <= 256 KiB decoded: {met}]")
        print(f"up-to-date client, nothing changed: {fetcher2.wire / KiB:.2f} KiB on the wire "
              f"({fetcher2.decoded / KiB:.2f} KiB decoded) for {', '.join(fetcher2.urls)}   "
              f"[target <= 4 KiB decoded: {'met' if fetcher2.decoded <= 4 * KiB else 'MISSED'}]")
    _ = build_signed_package


if __name__ == "__main__":
    main()
