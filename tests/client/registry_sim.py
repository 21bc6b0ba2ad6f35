"""A TUF repository built with python-tuf's own `tuf.api.metadata`, served over real HTTP on
127.0.0.1 (python-tuf's RepositorySimulator, but behind a socket so the client's httpx
fetcher, timeouts and caps run for real).

The layout is the registry contract's: consistent snapshots, top-level targets delegating
everything to succinct hashed bins (TAP 15), target paths `OWNER/NAME/VERSION.arf` with the
`custom.arfsec` field, and the few API routes a pull uses (`/api/v1/registry`,
`/api/v1/keys/{id}`, `/api/v1/packages/...` and its `/download`, Range included).

Attacks edit what is served: `repo.files[url_path] = bytes` (an old timestamp, a truncated
snapshot, ...), `repo.signers[role]` (sign with other keys), or `repo.hooks[url_path]` (a
callable writing its own response: drip, endless data, redirect).
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import re
import threading
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

from securesystemslib.signer import CryptoSigner
from tuf.api.metadata import (
    Delegations,
    Metadata,
    MetaFile,
    Root,
    Snapshot,
    SuccinctRoles,
    TargetFile,
    Targets,
    Timestamp,
)

TOP = ("root", "timestamp", "snapshot", "targets")


def _expiry(days: float = 1.0) -> dt.datetime:
    return (dt.datetime.now(dt.UTC) + dt.timedelta(days=days)).replace(microsecond=0)


class Repo:
    """Mutable repository state; `publish()` signs and serves a new consistent snapshot."""

    def __init__(self, bin_bits: int = 2) -> None:
        self.signers: dict[str, list[CryptoSigner]] = {r: [CryptoSigner.generate_ed25519()] for r in (*TOP, "bins")}
        root = Root(expires=_expiry(30), consistent_snapshot=True)
        for role in TOP:
            for s in self.signers[role]:
                root.add_key(s.public_key, role)
        self.root: Metadata[Root] = Metadata(root)
        self.targets: Metadata[Targets] = Metadata(Targets(expires=_expiry()))
        bin_key = self.signers["bins"][0].public_key
        self.succinct = SuccinctRoles([bin_key.keyid], 1, bin_bits, "bins")
        self.targets.signed.delegations = Delegations({bin_key.keyid: bin_key}, succinct_roles=self.succinct)
        self.bins: dict[str, Metadata[Targets]] = {n: Metadata(Targets(expires=_expiry()))
                                                   for n in self.succinct.get_roles()}
        self.snapshot: Metadata[Snapshot] = Metadata(Snapshot(expires=_expiry()))
        self.timestamp: Metadata[Timestamp] = Metadata(Timestamp(expires=_expiry()))
        self.targets.signed.version = 0
        self.snapshot.signed.version = 0
        self.timestamp.signed.version = 0
        for b in self.bins.values():
            b.signed.version = 0
        self.files: dict[str, bytes] = {}
        self.hooks: dict[str, Callable[[BaseHTTPRequestHandler], None]] = {}
        self.requests: list[tuple[str, dict[str, str]]] = []
        self.api_keys: dict[str, dict[str, Any]] = {}
        self.packages: dict[str, dict[str, Any]] = {}
        self.countersign: dict[str, str] = {}
        self._changed: set[str] = set(self.bins)
        self.publish_root()
        self.publish()

    # --- metadata ----------------------------------------------------------------------------

    def sign(self, md: Metadata[Any], role: str) -> bytes:
        md.signatures.clear()
        for s in self.signers[role]:
            md.sign(s, append=True)
        return md.to_bytes()

    def publish_root(self) -> bytes:
        data = self.sign(self.root, "root")
        self.files[f"/tuf/metadata/{self.root.signed.version}.root.json"] = data
        return data

    def publish(self, *, bump_targets: bool = True) -> None:
        """Re-sign every changed bin, targets (if asked), snapshot and timestamp."""
        for name in sorted(self._changed):
            md = self.bins[name]
            md.signed.version += 1
            self.files[f"/tuf/metadata/{md.signed.version}.{name}.json"] = self.sign(md, "bins")
        self._changed.clear()
        if bump_targets:
            self.targets.signed.version += 1
            self.files[f"/tuf/metadata/{self.targets.signed.version}.targets.json"] = self.sign(self.targets, "targets")
        meta = {"targets.json": MetaFile(self.targets.signed.version)}
        for name, md in self.bins.items():
            meta[f"{name}.json"] = MetaFile(md.signed.version)
        self.snapshot.signed.meta = meta
        self.snapshot.signed.version += 1
        snap = self.sign(self.snapshot, "snapshot")
        self.files[f"/tuf/metadata/{self.snapshot.signed.version}.snapshot.json"] = snap
        self.timestamp.signed.snapshot_meta = MetaFile(self.snapshot.signed.version, len(snap),
                                                       {"sha256": hashlib.sha256(snap).hexdigest()})
        self.timestamp.signed.version += 1
        self.files["/tuf/metadata/timestamp.json"] = self.sign(self.timestamp, "timestamp")

    def add_target(self, path: str, data: bytes, custom: dict[str, Any]) -> TargetFile:
        tf = TargetFile.from_data(path, data, ["sha256"])
        tf.unrecognized_fields["custom"] = custom
        name = self.succinct.get_role_for_target(path)
        self.bins[name].signed.targets[path] = tf
        self._changed.add(name)
        d, _, base = path.rpartition("/")
        self.files[f"/tuf/targets/{d}/{tf.hashes['sha256']}.{base}"] = data
        return tf

    # --- the API a pull uses ------------------------------------------------------------------

    def add_package(self, name: str, version: str, data: bytes, custom: dict[str, Any], *,
                    yanked: bool = False, published: str = "2026-12-17T08:00:00Z") -> None:
        pkg = self.packages.setdefault(name, {"name": name, "owner": name.split("/")[0], "versions": []})
        pkg["versions"].append({"name": name, "version": version, "sha256": hashlib.sha256(data).hexdigest(),
                                "size": len(data), "yanked": yanked, "publishedAt": published})
        self.files[f"/api/v1/packages/{name}/{version}/download"] = data
        self.add_target(f"{name}/{version}.arf", data, custom)

    def root_bytes(self, version: int = 1) -> bytes:
        return self.files[f"/tuf/metadata/{version}.root.json"]


class Server:
    """`repo` served on 127.0.0.1:<free port> by a threading HTTP server."""

    def __init__(self, repo: Repo) -> None:
        self.repo = repo
        handler = _handler(repo)
        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), handler)
        self.httpd.daemon_threads = True
        self.port = self.httpd.server_address[1]
        self.url = f"http://127.0.0.1:{self.port}"
        self._thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True)
        self._thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


def _handler(repo: Repo) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"

        def log_message(self, format: str, *args: Any) -> None:
            pass

        def do_GET(self) -> None:
            path = self.path.split("?", 1)[0]
            repo.requests.append((self.path, {k.lower(): v for k, v in self.headers.items()}))
            hook = repo.hooks.get(path)
            if hook is not None:
                hook(self)
                return
            if path == "/api/v1/registry":
                self.send_json(200, {"name": "sim", "apiVersion": 1,
                                     "tuf": {"metadataUrl": "/tuf/metadata/", "targetsUrl": "/tuf/targets/"},
                                     "countersignKey": repo.countersign, "limits": {"chunkBytes": 1 << 20}})
                return
            m = re.fullmatch(r"/api/v1/keys/([0-9a-f]{64})", path)
            if m:
                key = repo.api_keys.get(m.group(1))
                self.send_json(200, key) if key else self.send_error_json(404, "NAME_UNKNOWN", "no such key")
                return
            m = re.fullmatch(r"/api/v1/packages/([^/]+/[^/]+)", path)
            if m:
                pkg = repo.packages.get(m.group(1))
                self.send_json(200, pkg) if pkg else self.send_error_json(404, "NAME_UNKNOWN", "no such package")
                return
            data = repo.files.get(path)
            if data is None:
                self.send_error_json(404, "NAME_UNKNOWN", f"{path} not found")
                return
            self.send_bytes(data)

        def send_bytes(self, data: bytes, ctype: str = "application/octet-stream") -> None:
            rng = self.headers.get("range")
            m = re.fullmatch(r"bytes=(\d+)-(\d*)", rng or "")
            if m:
                first = int(m.group(1))
                last = min(int(m.group(2)) if m.group(2) else len(data) - 1, len(data) - 1)
                body = data[first:last + 1]
                self.send_response(206)
                self.send_header("Content-Range", f"bytes {first}-{last}/{len(data)}")
            else:
                body = data
                self.send_response(200)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("ETag", f'"sha256:{hashlib.sha256(data).hexdigest()}"')
            self.send_header("Accept-Ranges", "bytes")
            self.end_headers()
            self.wfile.write(body)

        def send_json(self, status: int, obj: Any) -> None:
            body = json.dumps(obj).encode()
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def send_error_json(self, status: int, code: str, message: str) -> None:
            self.send_json(status, {"errors": [{"code": code, "message": message, "detail": {}}]})

    return Handler


def snapshot_dir(d: Path) -> dict[str, bytes]:
    """Every file under `d` (symlinks as their targets' names), for byte-for-byte comparisons."""
    out: dict[str, bytes] = {}
    for p in sorted(d.rglob("*")):
        rel = str(p.relative_to(d))
        if p.is_symlink():
            out[rel] = b"->" + str(p.readlink()).encode()
        elif p.is_file():
            out[rel] = p.read_bytes()
    return out


# --- a published, signed sample package ------------------------------------------------------


def arf_custom(path: Path, name: str, version: str, signers: list[str], registry_keyid: str | None) -> dict[str, Any]:
    """The contract's `custom.arfsec` field, computed from the package as the server does."""
    from arfsec.container import ZipReader
    from arfsec.package import Package
    from arfsec.security.dsse import ENVELOPE_PATH

    with ZipReader(path) as r:
        envelope = r.read(ENVELOPE_PATH)
        sizes = {n: r.info(n).size for n in r.names()}
    lods: dict[str, Any] = {}
    with Package.open(path) as pkg:
        ix = pkg.index
        for asset in ix.doc.structure.assets:
            for li, lod in enumerate(asset.lods):
                items = ix.lod_data_items(ix.select(asset.id, li))
                names = sorted({it.uri.split("#", 1)[0] for it in items})
                lods[f"{asset.name}/{lod.name}"] = {"entries": names, "bytes": sum(sizes.get(n, 0) for n in names)}
    return {"arfsec": {"name": name, "version": version, "signers": signers, "registryKeyid": registry_keyid,
                       "envelope": {"name": ENVELOPE_PATH, "sha256": hashlib.sha256(envelope).hexdigest()},
                       "lods": lods}}


_BUILT: dict[tuple[str, str, int, str], tuple[Any, Any, bytes]] = {}


class Published:
    """A sample avatar signed by `alice` and countersigned by the registry, in `repo`.

    Built once per (name, version, vertices, variant) per test session: signing a sample
    takes seconds here, and the bytes do not depend on the test. `variant` gives the same
    avatar signed by other keys (an attacker's package under the same name).
    """

    def __init__(self, tmp: Path, repo: Repo, name: str = "alice/avatar", version: str = "1.0.0",
                 vertices: int = 3000, variant: str = "") -> None:
        key = (name, version, vertices, variant)
        if key not in _BUILT:
            _BUILT[key] = _build(tmp, name, version, vertices)
        self.alice, self.registry, self.data = _BUILT[key]
        self.name, self.version = name, version
        self.path = tmp / f"published{variant}.arf"
        self.path.write_bytes(self.data)
        repo.api_keys[self.alice.keyid] = {"keyid": self.alice.keyid, "user": "alice", "name": "laptop",
                                           "publicKeyPem": self.alice.public_key.to_pem().decode(), "revoked": False}
        repo.countersign.update(keyid=self.registry.keyid,
                                publicKeyPem=self.registry.public_key.to_pem().decode())
        self.custom = arf_custom(self.path, name, version, [self.alice.keyid], self.registry.keyid)
        repo.add_package(name, version, self.data, self.custom)
        repo.publish()


def _build(tmp: Path, name: str, version: str, vertices: int) -> tuple[Any, Any, bytes]:
    from arfsec.sample.build import SampleOptions, generate_sample
    from arfsec.security.keys import PrivateKey
    from arfsec.security.sign import sign_package

    alice = PrivateKey.generate("ed25519")
    registry = PrivateKey.generate("ed25519")
    path = tmp / ".build.arf"
    generate_sample(path, SampleOptions(vertices=vertices, seed=5))
    sign_package(path, alice, name=name, version=version)
    sign_package(path, registry)
    data = path.read_bytes()
    path.unlink()
    return alice, registry, data


def use_path_delegations(repo: Repo, graph: dict[str, list[str]]) -> None:
    """Replace the hashed bins by path delegations: `graph` maps a role ("targets" for the
    top level) to the roles it delegates to (every OWNER/NAME/VERSION path, non-terminating), so tests can build
    cycles, long chains and role names with path characters."""
    from tuf.api.metadata import DelegatedRole

    key = repo.signers["bins"][0].public_key

    def delegations(children: list[str]) -> Delegations:
        roles = {c: DelegatedRole(c, [key.keyid], 1, False, paths=["*/*/*"]) for c in children}
        return Delegations({key.keyid: key}, roles=roles)

    repo.targets.signed.delegations = delegations(graph.get("targets", []))
    names = {c for cs in graph.values() for c in cs}
    repo.bins = {n: Metadata(Targets(expires=_expiry())) for n in sorted(names)}
    for n, md in repo.bins.items():
        md.signed.version = 0
        if graph.get(n):
            md.signed.delegations = delegations(graph[n])
    repo._changed = set(repo.bins)
    repo.publish()


def list_in_role(repo: Repo, role: str, path: str, data: bytes) -> None:
    tf = TargetFile.from_data(path, data, ["sha256"])
    repo.bins[role].signed.targets[path] = tf
    repo._changed.add(role)
    repo.publish()
