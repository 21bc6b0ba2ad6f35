"""Two server processes on different ports sharing one database and one blob store serve one
registry (on PostgreSQL + SeaweedFS, and on SQLite + files sharing a data directory), with TUF
metadata updates serialised by the database lock."""

from __future__ import annotations

import threading
import time

import pytest
import sqlalchemy as sa
from tuf.ngclient import Updater

from registry import db as regdb
from tests.registry.helpers import Publisher, sha256, unique


def _versions(srv, role: str) -> list[int]:
    database = regdb.Database(srv.database or regdb.sqlite_url(srv.data_dir))
    try:
        with database.read() as conn:
            t = regdb.tuf_metadata
            return [int(v) for v in conn.execute(sa.select(t.c.version).where(t.c.role == role).order_by(t.c.version))
                    .scalars()]
    finally:
        database.dispose()


def _client(srv, tmp, name):
    meta, targets = tmp / name / "m", tmp / name / "t"
    meta.mkdir(parents=True)
    targets.mkdir(parents=True)
    return Updater(str(meta), srv.url + "/tuf/metadata/", str(targets), srv.url + "/tuf/targets/",
                   bootstrap=srv.root_path.read_bytes())


@pytest.mark.slow
def test_two_servers_share_one_registry_and_serialise_metadata_updates(fresh, sample_package, tmp_path):
    a = fresh().start()
    b = fresh(like=a).start()
    assert a.port != b.port
    pub = Publisher.register(a)
    names = [unique() for _ in range(8)]
    packages = [pub.package(sample_package, tmp_path, n) for n in names]
    ts_before, snap_before = _versions(a, "timestamp"), _versions(a, "snapshot")
    results: list = [None] * len(names)
    go = threading.Barrier(len(names))

    def publish(i: int) -> None:
        srv = (a, b)[i % 2]
        go.wait()
        results[i] = Publisher(srv, pub.key).publish(packages[i], names[i])

    threads = [threading.Thread(target=publish, args=(i,)) for i in range(len(names))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert [r.status_code for r in results] == [201] * len(names), [r.text for r in results]
    # one sequence of metadata versions, no gaps, no duplicates: the updates never interleaved
    ts, snap = _versions(a, "timestamp"), _versions(a, "snapshot")
    assert ts == list(range(1, ts_before[-1] + len(names) + 1))
    assert snap == list(range(1, snap_before[-1] + len(names) + 1))
    # both servers answer the same, and a TUF client of either finds every package
    for srv in (a, b):
        with srv.client(None) as c:
            assert c.get("/tuf/metadata/timestamp.json").content == a.client(None).get(
                "/tuf/metadata/timestamp.json").content
    for i, srv in enumerate((a, b)):
        up = _client(srv, tmp_path, f"c{i}")
        up.refresh()
        for n, r in zip(names, results, strict=True):
            info = up.get_targetinfo(f"{n}/1.0.0.arf")
            assert info is not None and info.hashes["sha256"] == r.json()["sha256"]
    # published through one, downloaded through the other
    with b.client(None) as c:
        body = c.get(f"/api/v1/packages/{names[0]}/1.0.0/download", follow_redirects=True).content
    assert sha256(body) == results[0].json()["sha256"]


@pytest.mark.slow
def test_a_held_repository_lock_makes_every_server_wait(fresh, sample_package, tmp_path):
    a = fresh().start()
    pub = Publisher.register(a)
    name = unique()
    data = pub.package(sample_package, tmp_path, name)
    database = regdb.Database(a.database or regdb.sqlite_url(a.data_dir))
    result: dict = {}
    try:
        with database.write() as conn:
            regdb.lock_repository(conn)  # another writer holds the repository lock
            t = threading.Thread(target=lambda: result.setdefault("r", pub.publish(data, name)))
            t.start()
            time.sleep(4)
            assert "r" not in result  # the publish waits for the lock ...
            with a.client(None) as c:  # ... while readers are not blocked
                assert c.get("/tuf/metadata/timestamp.json").status_code == 200
        t.join(timeout=60)
    finally:
        database.dispose()
    assert result["r"].status_code == 201  # ... and completes once it is released


def test_s3_download_redirects_to_a_short_lived_presigned_url(fresh, engine_kind, sample_package, tmp_path):
    if engine_kind != "postgresql-s3":
        pytest.skip("presigned redirects are an S3 feature; the file store serves the bytes itself")
    import httpx

    srv = fresh("--presign-seconds", "2").start()
    pub = Publisher.register(srv)
    name = unique()
    v = pub.publish(pub.package(sample_package, tmp_path, name), name).json()
    with srv.client() as c:
        r = c.get(f"/api/v1/packages/{name}/1.0.0/download")
    assert r.status_code == 307
    location = r.headers["location"]
    assert location.startswith(srv.env["AWS_ENDPOINT_URL"]) and r.headers["ETag"] == f'"sha256:{v["sha256"]}"'
    body = httpx.get(location)  # no Authorization header: the URL carries its own short-lived signature
    assert body.status_code == 200 and sha256(body.content) == v["sha256"]
    part = httpx.get(location, headers={"Range": "bytes=0-99"})
    assert part.status_code == 206 and part.content == body.content[:100]
    time.sleep(3)
    assert httpx.get(location).status_code == 403  # expired


@pytest.mark.slow
def test_gc_on_one_node_leaves_an_upload_in_progress_on_another(fresh, engine_kind, sample_package, tmp_path):
    """Nodes with their own DIR (a copy of the keys; docs/registry.md, Scale-out) share the upload
    rows: one node's gc must not end an upload whose staging file is on another node, until it
    has expired."""
    import shutil

    from tests.registry.conftest import Server
    from tests.registry.test_durability import gc

    if engine_kind == "sqlite-files":
        pytest.skip("SQLite + files scale out by sharing DIR, so every node sees every staging file")
    a = fresh().start()
    node_b = tmp_path / "node-b"
    node_b.mkdir()
    shutil.copytree(a.data_dir / "keys", node_b / "keys")
    b = Server(node_b, a.token, a.root_path, a.database, a.blobs, dict(a.env)).start()
    try:
        pub = Publisher.register(a)
        name = unique()
        data = pub.package(sample_package, tmp_path, name)
        half = len(data) // 2
        with b.client() as c:
            location = c.post("/api/v1/uploads", json={"name": name, "version": "1.0.0", "size": len(data)}).json()[
                "location"]
            r = c.patch(location, content=data[:half], headers={"Content-Range": f"bytes 0-{half - 1}/{len(data)}"})
            assert r.status_code == 202
            assert gc(a)["staleUploads"] == []  # a's gc: b's upload is not a's to end
            r = c.patch(location, content=data[half:],
                        headers={"Content-Range": f"bytes {half}-{len(data) - 1}/{len(data)}"})
            assert r.status_code == 202
            r = c.put(location, params={"digest": f"sha256:{sha256(data)}"})
            assert r.status_code == 201, r.text
            # an upload on b that has expired is removed by a's gc (its row; b's file by b's gc)
            other = unique()
            r = c.post("/api/v1/uploads", json={"name": other, "version": "1.0.0", "size": 10})
            upload_id = r.json()["uploadId"]
            assert upload_id in gc(a, "--upload-expiry", "0")["staleUploads"]
            assert c.get(r.json()["location"]).status_code == 404
    finally:
        b.stop()
