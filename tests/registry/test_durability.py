"""Durability and faults (SECURITY.md 10 E1-E4, E6-E9) against real server processes: kill -9 at
the points that matter, faults injected into the blob store and the staging writes, readers
racing writers, a corrupted blob, a restored old backup. Each asserts the error and that the
store is consistent: no visible version, database rows, TUF metadata and blobs byte for byte."""

from __future__ import annotations

import errno
import hashlib
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest
import sqlalchemy as sa
from tuf.api.exceptions import BadVersionNumberError
from tuf.ngclient import Updater

from arfsec.security import PrivateKey
from registry.blobserve import CHUNK
from tests.registry import helpers
from tests.registry.conftest import Server, inprocess_server
from tests.registry.helpers import Publisher, sha256, state, unique


def tuf_client(server: Server, tmp: Path, name: str = "client") -> Updater:
    meta, targets = tmp / name / "metadata", tmp / name / "targets"
    meta.mkdir(parents=True, exist_ok=True)
    targets.mkdir(parents=True, exist_ok=True)
    bootstrap = None if (meta / "root.json").exists() else server.root_path.read_bytes()
    return Updater(str(meta), server.url + "/tuf/metadata/", str(targets), server.url + "/tuf/targets/",
                   bootstrap=bootstrap)


def visible(server: Server, name: str, version: str = "1.0.0") -> bool:
    with server.client(None) as c:
        r = c.get(f"/api/v1/packages/{name}/{version}")
    assert r.status_code in (200, 404), r.text
    return r.status_code == 200


def integrity_ok(server: Server) -> None:
    if server.database is None:
        import sqlite3

        conn = sqlite3.connect(server.data_dir / "registry.db")
        try:
            assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        finally:
            conn.close()


def gc(server: Server, *args: str) -> dict:
    cmd = [sys.executable, "-m", "arfsec", "registry", "gc", "--data", str(server.data_dir), "--json", *args]
    if server.database:
        cmd += ["--database", server.database]
    if server.blobs:
        cmd += ["--blobs", server.blobs]
    out = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, **server.env}, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


# --- E1: kill -9 mid-upload -------------------------------------------------------------------


@pytest.mark.slow
def test_e1_kill9_mid_upload_leaves_nothing_visible_and_the_upload_resumes(fresh, big_sample, tmp_path):
    srv = fresh().start(crash_at="chunk")
    pub = Publisher.register(srv)
    name = unique()
    data = pub.package(big_sample, tmp_path, name)
    assert len(data) > 2 << 20
    before = state(srv)
    first = 1 << 20
    with srv.client() as c:
        location = c.post("/api/v1/uploads", json={"name": name, "version": "1.0.0", "size": len(data)}).json()[
            "location"]
        r = c.patch(location, content=data[:first], headers={"Content-Range": f"bytes 0-{first - 1}/{len(data)}"})
        assert r.status_code == 202
        with pytest.raises(httpx.HTTPError):  # the server dies part-way through this chunk
            c.patch(location, content=data[first:],
                    headers={"Content-Range": f"bytes {first}-{len(data) - 1}/{len(data)}"})
    assert srv.wait_dead() == -9
    assert state(srv) == before  # no partial blob, row or metadata
    stray = None
    if srv.blobs is None:  # a temporary blob file a crash left behind is removed at start
        stray = srv.data_dir / "blobs" / "sha256" / "ab" / ".tmp-deadbeef"
        stray.parent.mkdir(parents=True, exist_ok=True)
        stray.write_bytes(b"partial")
    srv.start()
    assert stray is None or not stray.exists()
    assert not visible(srv, name)
    with srv.client() as c:
        status = c.get(location).json()
        offset = status["offset"]
        assert first <= offset < len(data) and status["size"] == len(data)
        staged = srv.data_dir / "uploads" / location.rsplit("/", 1)[1]
        assert staged.read_bytes() == data[:offset]  # what is kept is exactly the client's bytes
        gap = c.patch(location, content=data[first:], headers={"Content-Range": f"bytes {first}-{len(data) - 1}/"
                                                                                f"{len(data)}"})
        if offset != first:
            assert gap.status_code == 416 and gap.headers["Range"] == f"bytes=0-{offset - 1}"
            r = c.patch(location, content=data[offset:],
                        headers={"Content-Range": f"bytes {offset}-{len(data) - 1}/{len(data)}"})
            assert r.status_code == 202, r.text
        done = c.put(location, params={"digest": f"sha256:{sha256(data)}"})
        assert done.status_code == 201, done.text
        body = c.get(f"/api/v1/packages/{name}/1.0.0/download", follow_redirects=True).content
        assert sha256(body) == done.json()["sha256"]
    integrity_ok(srv)


# --- E2 and E3: kill -9 between blob and commit, inside the commit, after it -------------------


@pytest.mark.slow
def test_e2_kill9_between_blob_and_commit_leaves_an_orphan_that_gc_collects(fresh, sample_package, tmp_path):
    srv = fresh().start(crash_at="after-blob")
    pub = Publisher.register(srv)
    name = unique()
    data = pub.package(sample_package, tmp_path, name)
    before = state(srv)
    with pytest.raises(httpx.HTTPError):
        pub.publish(data, name)
    assert srv.wait_dead() == -9
    after = state(srv)
    orphans = set(after["blobs"]) - set(before["blobs"])
    assert len(orphans) == 1  # the blob is stored ...
    assert {k: v for k, v in after.items() if k != "blobs"} == {k: v for k, v in before.items() if k != "blobs"}
    srv.start()
    assert not visible(srv, name)  # ... but nothing names it
    with srv.client(None) as c:
        assert c.get(f"/api/v1/packages/{name}").status_code == 404
    report = gc(srv, "--grace", "0")
    assert len(report["orphanBlobs"]) == 1
    assert state(srv) == before
    r = pub.publish(data, name)  # the retry publishes normally
    assert r.status_code == 201, r.text
    assert visible(srv, name)
    up = tuf_client(srv, tmp_path)
    up.refresh()
    assert up.get_targetinfo(f"{name}/1.0.0.arf").hashes["sha256"] == r.json()["sha256"]
    integrity_ok(srv)


@pytest.mark.slow
def test_e3_kill9_inside_the_commit_shows_nothing_and_after_it_everything(fresh, sample_package, tmp_path):
    """The version row and the TUF metadata naming it commit in one transaction: a crash inside it
    shows neither, a crash right after it shows both, consistent, to the API and to TUF clients."""
    srv = fresh().start(crash_at="in-commit")
    pub = Publisher.register(srv)
    name = unique()
    data = pub.package(sample_package, tmp_path, name)
    up = tuf_client(srv, tmp_path)
    up.refresh()
    before = state(srv)
    with pytest.raises(httpx.HTTPError):
        pub.publish(data, name)
    assert srv.wait_dead() == -9
    after = state(srv)
    assert {k: v for k, v in after.items() if k != "blobs"} == {k: v for k, v in before.items() if k != "blobs"}
    integrity_ok(srv)
    srv.start(crash_at="after-commit")
    assert not visible(srv, name)
    up = tuf_client(srv, tmp_path)
    up.refresh()
    assert up.get_targetinfo(f"{name}/1.0.0.arf") is None
    with pytest.raises(httpx.HTTPError):
        pub.publish(data, name)
    assert srv.wait_dead() == -9
    srv.start()
    assert visible(srv, name)
    up = tuf_client(srv, tmp_path)
    up.refresh()
    info = up.get_targetinfo(f"{name}/1.0.0.arf")
    assert info is not None
    with srv.client(None) as c:
        assert info.hashes["sha256"] == c.get(f"/api/v1/packages/{name}/1.0.0").json()["sha256"]
    again = pub.publish(data, name)  # the client retries: identical bytes, success, no change
    assert again.status_code == 201
    integrity_ok(srv)


# --- E4: write faults --------------------------------------------------------------------------


def test_e4_fsync_replace_and_enospc_faults_are_clean_errors_with_nothing_left(engine, sample_package, tmp_path,
                                                                             monkeypatch):
    data_dir = tmp_path / "data"
    token, _root = helpers.init_registry(data_dir, engine.database)
    key = PrivateKey.generate("ed25519")
    with inprocess_server(data_dir, engine) as (url, registry):
        srv = Server(data_dir, token, _root, engine.database, engine.blobs, dict(engine.env))
        srv.port = int(url.rsplit(":", 1)[1])
        with srv.client() as c:
            assert c.post("/api/v1/keys", json={"name": "k", "publicKeyPem": key.public_key.to_pem().decode()}
                          ).status_code == 201
        pub = Publisher(srv, key)
        name = unique()
        data = pub.package(sample_package, tmp_path, name)
        before = state(srv)

        def enospc(*_a, **_k):
            raise OSError(errno.ENOSPC, "No space left on device")

        faults = []
        if engine.blobs is None:
            import registry.blobs.files as files

            faults += [(files.os, "fsync"), (Path, "replace"), (files.os, "link")]
            monkeypatch.setattr(files.shutil, "copyfile", enospc)
        else:
            faults += [(registry.blobs.client, "upload_file")]
        for target, attr in faults:
            with monkeypatch.context() as m:
                m.setattr(target, attr, enospc)
                r = pub.publish(data, name)
            assert r.status_code == 500, (attr, r.text)
            assert r.json()["errors"][0]["code"] == "UNKNOWN"
            assert state(srv) == before, attr
            if engine.blobs is None:
                assert not list((data_dir / "blobs").rglob(".tmp-*")), attr
        # a disk filling up while a chunk is written: 500, and the upload is as before the chunk
        import registry.uploads as uploads

        with srv.client() as c:
            location = c.post("/api/v1/uploads", json={"name": name, "version": "1.0.0", "size": len(data)}).json()[
                "location"]
            calls = {"n": 0}
            real_write = os.write

            def write_then_fail(fd: int, b) -> int:
                calls["n"] += 1
                if calls["n"] > 1:
                    raise OSError(errno.ENOSPC, "No space left on device")
                return real_write(fd, b)

            with monkeypatch.context() as m:
                m.setattr(uploads.os, "write", write_then_fail)
                big = data[: 3 << 20] if len(data) > 3 << 20 else data
                r = c.patch(location, content=big, headers={"Content-Range": f"bytes 0-{len(big) - 1}/{len(data)}"})
            assert r.status_code in (500, 202), r.text
        # A server that answers before reading a whole body closes that connection (h11), so the
        # next requests go on a new one rather than racing the close.
        with srv.client() as c:
            status = c.get(location).json()
            staged = data_dir / "uploads" / location.rsplit("/", 1)[1]
            if r.status_code == 500:
                assert status["offset"] == 0 and staged.stat().st_size == 0
            assert helpers.upload(c, data, name, "1.0.0").status_code == 201  # the disk has room again
        assert not list((data_dir / "blobs").rglob(".tmp-*")) if engine.blobs is None else True


# --- E6: readers during publishes ---------------------------------------------------------------


@pytest.mark.slow
def test_e6_readers_during_publishes_see_old_or_new_complete_sets(server, publisher, sample_package, tmp_path):
    names = [unique() for _ in range(4)]
    packages = [publisher.package(sample_package, tmp_path, n) for n in names]
    stop = threading.Event()
    problems: list[str] = []
    rounds = {"n": 0}

    def reader() -> None:
        with server.client(None) as c:
            while not stop.is_set():
                seen = [n for n in names if c.get(f"/api/v1/packages/{n}/1.0.0").status_code == 200]
                ts = json.loads(c.get("/tuf/metadata/timestamp.json").content)["signed"]
                meta = ts["meta"]["snapshot.json"]
                snap_bytes = c.get(f"/tuf/metadata/{meta['version']}.snapshot.json").content
                if hashlib.sha256(snap_bytes).hexdigest() != meta["hashes"]["sha256"]:
                    problems.append("timestamp names a snapshot that is not served")
                snap = json.loads(snap_bytes)["signed"]["meta"]
                targets: dict = {}
                for role, info in snap.items():
                    if not role.startswith("bins-"):
                        continue
                    r = c.get(f"/tuf/metadata/{info['version']}.{role}")
                    if r.status_code != 200:
                        problems.append(f"snapshot names {info['version']}.{role}, not served")
                        continue
                    targets.update(json.loads(r.content)["signed"]["targets"])
                for n in seen:  # visible in the API before this metadata was read: it must be in it
                    if f"{n}/1.0.0.arf" not in targets:
                        problems.append(f"{n} visible but missing from the snapshot read after it")
                rounds["n"] += 1

    threads = [threading.Thread(target=reader) for _ in range(2)]
    for t in threads:
        t.start()
    try:
        for n, data in zip(names, packages, strict=True):
            assert publisher.publish(data, n).status_code == 201
    finally:
        time.sleep(0.3)
        stop.set()
        for t in threads:
            t.join()
    assert rounds["n"] > 0 and problems == []
    up = tuf_client(server, tmp_path)
    up.refresh()
    assert all(up.get_targetinfo(f"{n}/1.0.0.arf") for n in names)


# --- E7: power loss on SQLite ----------------------------------------------------------------


@pytest.mark.slow
def test_e7_sqlite_files_frozen_at_random_points_open_intact_with_every_acknowledged_publish(
        fresh, engine_kind, sample_package, tmp_path):
    """The server is frozen (SIGSTOP) at random moments during publishes, and its database and WAL
    files copied as a power cut would leave them (synchronous=FULL fsyncs each commit before
    acknowledging it); each copy must open, pass integrity_check and hold every publish
    acknowledged before the freeze, with its TUF target."""
    if engine_kind != "sqlite-files":
        pytest.skip("SQLite power-loss simulation (PostgreSQL has its own WAL and fsync guarantees)")
    import random
    import shutil
    import signal
    import sqlite3

    srv = fresh().start()
    pub = Publisher.register(srv)
    names = [unique() for _ in range(6)]
    packages = [pub.package(sample_package, tmp_path, n) for n in names]
    acknowledged: list[str] = []
    copies: list[tuple[Path, list[str]]] = []
    done = threading.Event()

    def freezer() -> None:
        rng = random.Random(7)
        i = 0
        while not done.is_set():
            time.sleep(rng.uniform(0.05, 0.4))
            assert srv.proc is not None
            acked = list(acknowledged)
            srv.proc.send_signal(signal.SIGSTOP)
            try:
                out = tmp_path / f"copy{i}"
                out.mkdir()
                for suffix in ("", "-wal"):
                    src = srv.data_dir / f"registry.db{suffix}"
                    if src.exists():
                        shutil.copyfile(src, out / src.name)
            finally:
                srv.proc.send_signal(signal.SIGCONT)
            copies.append((out, acked))
            i += 1

    t = threading.Thread(target=freezer)
    t.start()
    try:
        for n, data in zip(names, packages, strict=True):
            r = pub.publish(data, n)
            assert r.status_code == 201, r.text
            acknowledged.append(n)
    finally:
        done.set()
        t.join()
    assert copies
    for out, acked in copies:
        conn = sqlite3.connect(out / "registry.db")
        try:
            assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
            present = {f"{o}/{p}" for o, p in conn.execute(
                "SELECT p.owner, p.name FROM versions v JOIN packages p ON p.id = v.package_id")}
            assert set(acked) <= present, (out, acked, present)
            bins = {}
            for _role, data in conn.execute("SELECT role, data FROM tuf_metadata t WHERE role LIKE 'bins-%' AND "
                                           "version = (SELECT max(version) FROM tuf_metadata u WHERE u.role = t.role)"):
                bins.update(json.loads(data)["signed"]["targets"])
            assert {f"{n}/1.0.0.arf" for n in acked} <= set(bins)
        finally:
            conn.close()


# --- E8: a corrupted blob ----------------------------------------------------------------------


def _corrupt(srv: Server, sha: str) -> None:
    if srv.blobs is None:
        path = srv.data_dir / "blobs" / "sha256" / sha[:2] / sha
        data = bytearray(path.read_bytes())
        data[len(data) // 2] ^= 0xFF
        path.chmod(0o644)
        path.write_bytes(bytes(data))
        return
    import boto3

    bucket, _, prefix = srv.blobs[len("s3://"):].partition("/")
    s3 = boto3.client("s3", endpoint_url=srv.env["AWS_ENDPOINT_URL"], region_name="us-east-1",
                      aws_access_key_id=srv.env["AWS_ACCESS_KEY_ID"],
                      aws_secret_access_key=srv.env["AWS_SECRET_ACCESS_KEY"])
    key = f"{prefix}/sha256/{sha[:2]}/{sha}"
    data = bytearray(s3.get_object(Bucket=bucket, Key=key)["Body"].read())
    data[len(data) // 2] ^= 0xFF
    s3.put_object(Bucket=bucket, Key=key, Body=bytes(data))


@pytest.fixture(scope="module")
def one_chunk_sample(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A sample small enough to be served in one read (under `registry.blobserve.CHUNK`)."""
    from arfsec import SampleOptions, generate_sample

    path = tmp_path_factory.mktemp("one-chunk") / "avatar.arf"
    generate_sample(path, SampleOptions(vertices=200, joints=10, blendshapes=1, seed=5))
    return path


@pytest.mark.parametrize("size", ["small", "big"])
def test_e8_a_corrupted_blob_is_detected_and_never_served_again(server, publisher, one_chunk_sample, big_sample,
                                                                 tmp_path, size):
    name = unique()
    data = publisher.package(one_chunk_sample if size == "small" else big_sample, tmp_path, name)
    assert (len(data) <= CHUNK) == (size == "small")
    v = publisher.publish(data, name).json()
    _corrupt(server, v["sha256"])
    url = f"/api/v1/packages/{name}/1.0.0/download"
    with server.client(None) as c:
        if server.blobs is None and size == "big":
            # the first whole download hashes as it streams: the corrupt body is cut short
            with pytest.raises(httpx.HTTPError):
                c.get(url).read()
        elif server.blobs is None:
            # a blob of one chunk is read and hashed before a byte is sent: refused outright
            r = c.get(url)
            assert r.status_code == 503 and r.json()["errors"][0]["code"] == "BLOB_CORRUPT"
        else:
            # S3 serves by presigned redirect: the TUF client's hash check refuses it; the scrub finds it
            body = c.get(url, follow_redirects=True).content
            assert sha256(body) != v["sha256"]
            report = gc(server, "--scrub", "--grace", "86400")
            assert v["sha256"] in report["corruptBlobs"]
        r = c.get(url)
        assert r.status_code == 503 and r.json()["errors"][0]["code"] == "BLOB_CORRUPT"
        assert r.json()["errors"][0]["detail"]["sha256"] == v["sha256"]
        r = c.get(f"/tuf/targets/{name.rsplit('/', 1)[0]}/{name.rsplit('/', 1)[1]}/{v['sha256']}.1.0.0.arf")
        assert r.status_code == 503
    assert "ALERT" in server.log() or server.blobs is not None


# --- E9: a restored old backup -------------------------------------------------------------------


def _backup(srv: Server) -> dict:
    from registry import db as regdb

    database = regdb.Database(srv.database or regdb.sqlite_url(srv.data_dir))
    try:
        with database.read() as conn:
            return {t.name: [dict(r._mapping) for r in conn.execute(t.select())] for t in regdb.metadata.sorted_tables}
    finally:
        database.dispose()


def _restore(srv: Server, backup: dict) -> None:
    from registry import db as regdb

    database = regdb.Database(srv.database or regdb.sqlite_url(srv.data_dir))
    try:
        with database.write() as conn:
            for t in reversed(regdb.metadata.sorted_tables):
                conn.execute(sa.delete(t))
            for t in regdb.metadata.sorted_tables:
                if backup[t.name]:
                    conn.execute(sa.insert(t), backup[t.name])
    finally:
        database.dispose()


@pytest.mark.slow
def test_e9_restored_old_backup_refuses_to_publish_metadata_that_goes_backwards(fresh, sample_package, tmp_path):
    srv = fresh().start()
    pub = Publisher.register(srv)
    names = [unique() for _ in range(3)]
    assert pub.publish(pub.package(sample_package, tmp_path, names[0]), names[0]).status_code == 201
    srv.stop()
    backup = _backup(srv)
    srv.start()
    assert pub.publish(pub.package(sample_package, tmp_path, names[1]), names[1]).status_code == 201
    up = tuf_client(srv, tmp_path)
    up.refresh()  # this client has seen the newer metadata
    srv.stop()
    _restore(srv, backup)  # the operator restores the old database backup
    srv.start()
    before = state(srv)
    data = pub.package(sample_package, tmp_path, names[2])
    r = pub.publish(data, names[2])
    assert r.status_code == 503, r.text
    err = r.json()["errors"][0]
    assert err["code"] == "METADATA_ROLLBACK" and err["detail"]["mark"] > err["detail"]["version"]
    assert state(srv) == before
    with pytest.raises(BadVersionNumberError):  # and a client that saw newer metadata reports rollback
        tuf_client(srv, tmp_path).refresh()
