"""Shared by the registry benchmarks: a real `arf registry serve` process, big signed packages,
nginx on a free port, SeaweedFS, and an upload client. Not a benchmark itself."""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

BLOB = 64 << 20
CHUNK = 8 << 20


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def build_signed_package(path: Path, size_mib: int, key, name: str, version: str = "1.0.0") -> int:
    """The sample avatar plus 64 MiB data entries up to `size_mib`, every entry STORED, signed."""
    from arfsec.container import ZipReader, ZipWriter, canonical_order
    from arfsec.sample.build import SampleOptions, generate_sample
    from arfsec.security import sign_package

    sample = path.with_suffix(".sample.arf")
    generate_sample(sample, SampleOptions(vertices=3000, seed=1))
    block = bytearray(os.urandom(BLOB))
    with ZipReader(sample) as r, path.open("wb") as out:
        remaining = size_mib * (1 << 20) - sample.stat().st_size
        blobs = {f"data/blob{i:03d}.bin": i for i in range(max(0, -(-remaining // BLOB)))}
        w = ZipWriter(out)
        for n in canonical_order([*r.names(), *blobs]):
            if n in blobs:
                block[:8] = blobs[n].to_bytes(8, "little")
                last = n == max(blobs)
                size = remaining - BLOB * (len(blobs) - 1) if last else BLOB
                w.add(n, bytes(block[:max(size, 1024)]), compress=False)
            else:
                w.add(n, r.read(n), compress=False)
        w.close()
    sample.unlink()
    sign_package(path, key, name=name, version=version)
    return path.stat().st_size


def sha256_seconds(path: Path) -> float:
    t = time.perf_counter()
    h = hashlib.sha256()
    with path.open("rb", buffering=0) as f:
        buf = bytearray(1 << 20)
        view = memoryview(buf)
        while n := f.readinto(buf):
            h.update(view[:n])
    return time.perf_counter() - t


class Registry:
    """init + serve in a temporary directory (optionally on PostgreSQL/S3)."""

    def __init__(self, tmp: Path, *, bin_bits: int | None = None, database: str | None = None, blobs: str | None = None,
                 env: dict[str, str] | None = None, extra: tuple[str, ...] = ()) -> None:
        from registry.service import init_registry
        from registry.settings import Settings

        self.data = tmp / "data"
        self.database, self.blobs, self.env, self.extra = database, blobs, env or {}, extra
        bits = {} if bin_bits is None else {"bit_length": bin_bits}  # None: init's default
        self.token, self.root = init_registry(Settings(data_dir=self.data, database_url=database), **bits)
        self.proc: subprocess.Popen[bytes] | None = None
        self.port = 0

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> Registry:
        self.port = free_port()
        args = [sys.executable, "-m", "arfsec", "registry", "serve", "--data", str(self.data), "--port",
                str(self.port), "--log-level", "warning", "--max-package-bytes", str(4 << 30), *self.extra]
        if self.database:
            args += ["--database", self.database]
        if self.blobs:
            args += ["--blobs", self.blobs]
        self.proc = subprocess.Popen(args, env={**os.environ, **self.env}, cwd=ROOT)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            try:
                if httpx.get(self.url + "/api/v1/registry", timeout=2).status_code == 200:
                    return self
            except httpx.HTTPError:
                time.sleep(0.2)
        raise SystemExit("the registry did not start")

    def stop(self) -> None:
        if self.proc is not None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait(timeout=30)
            self.proc = None

    def client(self) -> httpx.Client:
        return httpx.Client(base_url=self.url, headers={"Authorization": f"Bearer {self.token}"}, timeout=600)

    def register(self, key) -> None:
        with self.client() as c:
            r = c.post("/api/v1/keys", json={"name": "bench", "publicKeyPem": key.public_key.to_pem().decode()})
            assert r.status_code == 201, r.text


def upload(client: httpx.Client, path: Path, name: str, version: str) -> tuple[dict, float, float]:
    """Upload in 8 MiB chunks; returns (version object, seconds sending chunks, seconds finalising)."""
    size = path.stat().st_size
    h = hashlib.sha256()
    r = client.post("/api/v1/uploads", json={"name": name, "version": version, "size": size})
    r.raise_for_status()
    location = r.json()["location"]
    t0 = time.perf_counter()
    with path.open("rb") as f:
        start = 0
        while chunk := f.read(CHUNK):
            h.update(chunk)
            r = client.patch(location, content=chunk,
                             headers={"Content-Range": f"bytes {start}-{start + len(chunk) - 1}/{size}"})
            r.raise_for_status()
            start += len(chunk)
    t1 = time.perf_counter()
    r = client.put(location, params={"digest": f"sha256:{h.hexdigest()}"})
    t2 = time.perf_counter()
    if r.status_code != 201:
        raise SystemExit(f"publish failed: {r.text}")
    return r.json(), t1 - t0, t2 - t1


class Nginx:
    """nginx serving one directory on a free loopback port (`apt-get install nginx`)."""

    def __init__(self, root: Path) -> None:
        self.binary = shutil.which("nginx") or "/usr/sbin/nginx"
        if not Path(self.binary).exists():
            raise FileNotFoundError("nginx is not installed (apt-get install nginx)")
        self.port = free_port()
        self.dir = Path(tempfile.mkdtemp(prefix="bench-nginx-"))
        conf = self.dir / "nginx.conf"
        conf.write_text(f"""
{"user root;" if os.geteuid() == 0 else ""} daemon off; worker_processes 1;
pid {self.dir}/nginx.pid; error_log {self.dir}/error.log;
events {{ worker_connections 64; }}
http {{ access_log off; sendfile on; tcp_nopush on; client_body_temp_path {self.dir};
  proxy_temp_path {self.dir}; fastcgi_temp_path {self.dir}; uwsgi_temp_path {self.dir}; scgi_temp_path {self.dir};
  server {{ listen 127.0.0.1:{self.port}; root {root}; }} }}
""")
        self.proc = subprocess.Popen([self.binary, "-c", str(conf), "-p", str(self.dir)])
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            try:
                httpx.get(f"http://127.0.0.1:{self.port}/", timeout=1)
                return
            except httpx.HTTPError:
                time.sleep(0.1)
        raise SystemExit("nginx did not start")

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(timeout=10)
        shutil.rmtree(self.dir, ignore_errors=True)


def timed_download(url: str, *, follow: bool = True, expect: int | None = None) -> float:
    """Seconds to read `url`'s body over a plain socket (1 MiB recv_into, nothing written), following a
    307 to another origin without any credentials. A raw client, so the server, not the client's
    HTTP parsing, is what is measured; the same for every server."""
    from urllib.parse import urlsplit

    t = time.perf_counter()
    for _hop in range(3):
        parts = urlsplit(url)
        path = parts.path + (f"?{parts.query}" if parts.query else "")
        with socket.create_connection((parts.hostname, parts.port or 80), timeout=600) as s:
            s.sendall(f"GET {path} HTTP/1.1\r\nHost: {parts.netloc}\r\nConnection: close\r\n\r\n".encode())
            head = b""
            while b"\r\n\r\n" not in head:
                more = s.recv(65536)
                if not more:
                    raise SystemExit(f"{url}: connection closed in the headers")
                head += more
            header_bytes, _, body = head.partition(b"\r\n\r\n")
            lines = header_bytes.decode("latin-1").split("\r\n")
            status = int(lines[0].split()[1])
            headers = {k.lower(): v.strip() for k, _, v in (ln.partition(":") for ln in lines[1:])}
            if status == 307 and follow:
                url = headers["location"]
                continue
            if status != 200:
                raise SystemExit(f"{url}: HTTP {status}")
            length = int(headers["content-length"])
            n = len(body)
            buf = bytearray(1 << 20)
            while n < length:
                got = s.recv_into(buf)
                if not got:
                    break
                n += got
        seconds = time.perf_counter() - t
        if expect is not None and n != expect:
            raise SystemExit(f"{url}: got {n} bytes, expected {expect}")
        return seconds
    raise SystemExit(f"{url}: too many redirects")
