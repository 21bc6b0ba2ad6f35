"""Publish hashes the package once, as it arrives (registry.uploads, arfsec.container.received):
finalising verifies every entry against the signed manifest without reading any entry again,
after a rolled-back chunk and after a server restart mid-upload too. Real uvicorn (in this
process, so the hashing function can be watched) on both engine pairs."""

from __future__ import annotations

import hashlib
from pathlib import Path

import httpx
import pytest

from arfsec.security import PrivateKey, TrustPolicy, verify_package
from tests.registry import helpers
from tests.registry.conftest import inprocess_server
from tests.registry.helpers import sha256, unique


@pytest.fixture
def reads(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Names of the entries that verification reads and hashes (instead of a digest from receipt)."""
    from arfsec.security import _hashing

    seen: list[str] = []
    real = _hashing._digest_one

    def watched(reader, name, buffer):  # type: ignore[no-untyped-def]
        seen.append(name)
        return real(reader, name, buffer)

    monkeypatch.setattr(_hashing, "_digest_one", watched)
    return seen


def _client(url: str, token: str) -> httpx.Client:
    return httpx.Client(base_url=url, headers={"Authorization": f"Bearer {token}"}, timeout=120)


def _register(c: httpx.Client) -> PrivateKey:
    key = PrivateKey.generate("ed25519")
    r = c.post("/api/v1/keys", json={"name": "main", "publicKeyPem": key.public_key.to_pem().decode()})
    assert r.status_code == 201, r.text
    return key


def _check_stored(c: httpx.Client, name: str, key: PrivateKey, tmp: Path) -> None:
    """The stored package is the countersigned one and verifies in full, read from scratch."""
    r = c.get(f"/api/v1/packages/{name}/1.0.0/download", follow_redirects=True)
    assert r.status_code == 200
    info = c.get(f"/api/v1/packages/{name}/1.0.0").json()
    assert hashlib.sha256(r.content).hexdigest() == info["sha256"]
    out = tmp / "stored.arf"
    out.write_bytes(r.content)
    registry_key = c.get("/api/v1/registry").json()["countersignKey"]["publicKeyPem"]
    from arfsec.security import load_public_key

    verify_package(out, policy=TrustPolicy([key.public_key, load_public_key(registry_key.encode())], threshold=2))


def _signed(c: httpx.Client, sample_package: Path, tmp: Path, reads: list[str]) -> tuple[PrivateKey, str, bytes]:
    """A key registered to the account and a package signed by it under a new name; `reads`
    cleared (signing here hashed its entries: from now on only the server runs)."""
    key = _register(c)
    name = unique()
    data = helpers.signed_copy(sample_package, tmp / "p.arf", key, name, "1.0.0").read_bytes()
    reads.clear()
    return key, name, data


def _first_half(c: httpx.Client, name: str, data: bytes) -> tuple[str, int]:
    """An upload started and its first half sent: (its location, the half's length)."""
    location = c.post("/api/v1/uploads", json={"name": name, "version": "1.0.0", "size": len(data)}).json()[
        "location"]
    half = len(data) // 2
    assert c.patch(location, content=data[:half],
                   headers={"Content-Range": f"bytes 0-{half - 1}/{len(data)}"}).status_code == 202
    return location, half


@pytest.mark.slow
def test_finalise_reads_no_entry_again(engine, tmp_path, sample_package, reads):
    token, _root = helpers.init_registry(tmp_path / "reg", engine.database)
    with inprocess_server(tmp_path / "reg", engine) as (url, _registry), _client(url, token) as c:
        key, name, data = _signed(c, sample_package, tmp_path, reads)
        r = helpers.upload(c, data, name, "1.0.0", chunk=7919)  # local headers split across chunks
        assert r.status_code == 201, r.text
        assert reads == []  # every entry was checked against its digest from receipt
        _check_stored(c, name, key, tmp_path)


@pytest.mark.slow
def test_a_rolled_back_chunk_leaves_the_receipt_hashes_right(engine, tmp_path, sample_package, reads):
    token, _root = helpers.init_registry(tmp_path / "reg", engine.database)
    with inprocess_server(tmp_path / "reg", engine) as (url, _registry), _client(url, token) as c:
        key, name, data = _signed(c, sample_package, tmp_path, reads)
        location, half = _first_half(c, name, data)

        def too_long():  # streamed without a Content-Length: the excess shows only after writes
            yield data[half:half + (3 << 20)]
            yield b"\0" * (3 << 20)

        end = min(len(data), half + (3 << 20)) - 1
        r = c.patch(location, content=too_long(), headers={"Content-Range": f"bytes {half}-{end}/{len(data)}"})
        assert r.status_code == 400 and r.json()["errors"][0]["code"] == "SIZE_INVALID"
        assert c.get(location).json()["offset"] == half
        rest = data[half:]
        assert c.patch(location, content=rest,
                       headers={"Content-Range": f"bytes {half}-{len(data) - 1}/{len(data)}"}).status_code == 202
        r = c.put(location, params={"digest": f"sha256:{sha256(data)}"})
        assert r.status_code == 201, r.text
        assert reads == []
        _check_stored(c, name, key, tmp_path)


@pytest.mark.slow
def test_a_restart_mid_upload_rebuilds_the_receipt_hashes(engine, tmp_path, sample_package, reads):
    """Another process (here: a new Registry over the same data) has no hashes in memory: it
    rebuilds them from the staging file once, in one read, and finalising still reads no entry."""
    token, _root = helpers.init_registry(tmp_path / "reg", engine.database)
    with inprocess_server(tmp_path / "reg", engine) as (url, _registry), _client(url, token) as c:
        key, name, data = _signed(c, sample_package, tmp_path, reads)
        location, half = _first_half(c, name, data)
    with inprocess_server(tmp_path / "reg", engine) as (url, registry), _client(url, token) as c:
        upload_id = location.rsplit("/", 1)[1]
        assert upload_id not in registry.staging._scanners  # nothing carried over in memory
        assert c.patch(location, content=data[half:],
                       headers={"Content-Range": f"bytes {half}-{len(data) - 1}/{len(data)}"}).status_code == 202
        r = c.put(location, params={"digest": f"sha256:{sha256(data)}"})
        assert r.status_code == 201, r.text
        assert reads == []
        _check_stored(c, name, key, tmp_path)
