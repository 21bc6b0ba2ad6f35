"""Helpers for the registry tests: init, signed packages, uploads, and the store's state."""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx

from arfsec.security import PrivateKey, sign_package

if TYPE_CHECKING:
    from tests.registry.conftest import Server

CHUNK = 64 * 1024


def init_registry(data_dir: Path, database: str | None, **init: Any) -> tuple[str, Path]:
    """`arf registry init` in this process (the CLI itself is tested in test_cli.py)."""
    from registry.service import init_registry as init_
    from registry.settings import Settings

    init.setdefault("bit_length", 4)
    extra = {"expiry": init.pop("expiry")} if "expiry" in init else {}
    return init_(Settings(data_dir=data_dir, database_url=database, **extra), **init)


def unique(prefix: str = "avatar") -> str:
    """A package name no other test uses, under an owner of its own (so per-owner quotas and
    listings of one test never see another's): `o<random>/<prefix>`."""
    return f"o{os.urandom(5).hex()}/{prefix}"


def signed_copy(sample: Path, out: Path, key: PrivateKey, name: str, version: str,
                now: dt.datetime | None = None) -> Path:
    shutil.copyfile(sample, out)
    sign_package(out, key, name=name, version=version, now=now)
    return out


def arf(home: Path, *args: str, stdin: str | None = None) -> subprocess.CompletedProcess[str]:
    """`arf ARGS` in a child process with its own ARFSEC_HOME and passphrase (no registry default)."""
    env = {**os.environ, "ARFSEC_HOME": str(home), "ARFSEC_PASSPHRASE": "correct horse battery staple"}
    env.pop("ARFSEC_REGISTRY", None)
    return subprocess.run([sys.executable, "-m", "arfsec", *args], capture_output=True, text=True, timeout=180,
                          env=env, input=stdin)


def json_ok(out: subprocess.CompletedProcess[str]) -> dict[str, Any]:
    """The `--json` answer of a command that must have succeeded."""
    assert out.returncode == 0, (out.args, out.stdout, out.stderr)
    return dict(json.loads(out.stdout))


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def upload(client: httpx.Client, data: bytes, name: str, version: str, *, chunk: int = CHUNK,
           digest: str | None = None) -> httpx.Response:
    """Start, send every chunk, finalise; returns the finalising response (or the first refusal)."""
    r = client.post("/api/v1/uploads", json={"name": name, "version": version, "size": len(data)})
    if r.status_code != 202:
        return r
    location = r.json()["location"]
    for start in range(0, len(data), chunk):
        piece = data[start:start + chunk]
        r = client.patch(location, content=piece,
                         headers={"Content-Range": f"bytes {start}-{start + len(piece) - 1}/{len(data)}"})
        if r.status_code != 202:
            return r
    return client.put(location, params={"digest": digest or f"sha256:{sha256(data)}"})


@dataclass
class Publisher:
    server: Server
    key: PrivateKey

    @classmethod
    def register(cls, server: Server) -> Publisher:
        key = PrivateKey.generate("ed25519")
        with server.client() as c:
            r = c.post("/api/v1/keys", json={"name": "main", "publicKeyPem": key.public_key.to_pem().decode()})
            assert r.status_code == 201, r.text
        return cls(server, key)

    def package(self, sample: Path, tmp: Path, name: str, version: str = "1.0.0",
                now: dt.datetime | None = None) -> bytes:
        out = tmp / f"{name.replace('/', '_')}-{version}-{os.urandom(4).hex()}.arf"
        return signed_copy(sample, out, self.key, name, version, now).read_bytes()

    def publish(self, data: bytes, name: str, version: str = "1.0.0", **kw: Any) -> httpx.Response:
        with self.server.client() as c:
            return upload(c, data, name, version, **kw)


def state(server: Server) -> dict[str, Any]:
    """Everything a publish could change, byte for byte: rows of the tables that make versions
    visible, every TUF metadata file's bytes, and every stored blob's bytes (as sha256)."""
    from registry import db as regdb

    url = server.database or regdb.sqlite_url(server.data_dir)
    database = regdb.Database(url)
    out: dict[str, Any] = {}
    try:
        with database.read() as conn:
            for table in (regdb.packages, regdb.versions, regdb.tuf_marks, regdb.signing_keys, regdb.corrupt_blobs,
                          regdb.accounts, regdb.tokens, regdb.package_acl, regdb.access_requests, regdb.licences):
                out[table.name] = [tuple(r) for r in conn.execute(table.select().order_by(*table.primary_key))]
            t = regdb.tuf_metadata
            out["tuf"] = [(r.role, r.version, sha256(bytes(r.data)))
                          for r in conn.execute(t.select().order_by(t.c.role, t.c.version))]
    finally:
        database.dispose()
    out["blobs"] = blob_listing(server)
    return out


def audit_lines(server: Server, **match: Any) -> list[dict[str, Any]]:
    """The audit log's lines (read from the database) whose fields equal `match`
    (`detail__KEY=value` matches inside the JSON detail)."""
    import json

    from registry import db as regdb

    database = regdb.Database(server.database or regdb.sqlite_url(server.data_dir))
    try:
        with database.read() as conn:
            rows = [dict(r._mapping) for r in conn.execute(regdb.audit_log.select().order_by(regdb.audit_log.c.seq))]
    finally:
        database.dispose()
    out = []
    for r in rows:
        r["detail"] = json.loads(r["detail"])
        if all((r["detail"].get(k[8:]) if k.startswith("detail__") else r.get(k)) == v for k, v in match.items()):
            out.append(r)
    return out


def blob_listing(server: Server) -> dict[str, str]:
    """Blob name -> sha256 of its bytes as stored."""
    if server.blobs is None:
        root = server.data_dir / "blobs"
        return {str(p.relative_to(root)): sha256(p.read_bytes()) for p in sorted(root.rglob("*")) if p.is_file()}
    import boto3

    bucket, _, prefix = server.blobs[len("s3://"):].partition("/")
    s3 = boto3.client("s3", endpoint_url=server.env["AWS_ENDPOINT_URL"], region_name="us-east-1",
                      aws_access_key_id=server.env["AWS_ACCESS_KEY_ID"],
                      aws_secret_access_key=server.env["AWS_SECRET_ACCESS_KEY"])
    out = {}
    for page in s3.get_paginator("list_objects_v2").paginate(Bucket=bucket, Prefix=prefix):
        for obj in page.get("Contents", []):
            body = s3.get_object(Bucket=bucket, Key=obj["Key"])["Body"].read()
            out[obj["Key"]] = sha256(body)
    return out
