"""Publishing against the real server: authorisation, names, limits, immutability, signatures and
concurrency (SECURITY.md 10 D1, D5, D9, D10, E5). Every refusal asserts its OCI error AND that
nothing moved: database rows, TUF metadata and the blob store, byte for byte."""

from __future__ import annotations

import datetime as dt
import socket
import threading
import zipfile

import pytest

from arfsec.security import PrivateKey
from tests.registry import helpers
from tests.registry.conftest import SHARED_MAX_OWNER, SHARED_MAX_PACKAGE
from tests.registry.helpers import sha256, state, unique


def error(r, code: str, status: int) -> dict:
    assert r.status_code == status, r.text
    body = r.json()
    assert body["errors"][0]["code"] == code, body
    return body["errors"][0]


def refusals(server, code: str) -> list[dict]:
    """The `request.refused` audit lines with `code` so far (the session's server serves this
    test worker alone, so a test's before/after difference is its own)."""
    return helpers.audit_lines(server, action="request.refused", detail__code=code)


# --- D1: no credentials --------------------------------------------------------------------


def test_d1_push_without_credentials_is_401_and_stores_nothing(server, publisher, sample_package, tmp_path):
    name = unique()
    data = publisher.package(sample_package, tmp_path, name)
    before = state(server)
    with server.client(None) as anon, server.client("arfreg_not-a-real-token") as wrong:
        for c in (anon, wrong):
            r = c.post("/api/v1/uploads", json={"name": name, "version": "1.0.0", "size": len(data)})
            error(r, "UNAUTHORIZED", 401)
            assert r.headers["WWW-Authenticate"].startswith('Bearer realm="arfsec"')
            r = c.post("/api/v1/keys", json={"name": "k", "publicKeyPem": publisher.key.public_key.to_pem().decode()})
            error(r, "UNAUTHORIZED", 401)
    # an upload started with credentials cannot be continued or finalised without them
    with server.client() as c:
        location = c.post("/api/v1/uploads", json={"name": name, "version": "1.0.0", "size": len(data)}).json()[
            "location"]
    with server.client(None) as anon:
        r = anon.patch(location, content=data, headers={"Content-Range": f"bytes 0-{len(data) - 1}/{len(data)}"})
        error(r, "UNAUTHORIZED", 401)
        error(anon.put(location, params={"digest": f"sha256:{sha256(data)}"}), "UNAUTHORIZED", 401)
    with server.client() as c:
        assert c.get(location).json() == {"offset": 0, "size": len(data)}
        assert c.delete(location).status_code == 204
    assert state(server) == before


# --- D5: names -------------------------------------------------------------------------------

BAD_NAMES = ["../../etc", "alice/../bob", "Alice/Avatar", "alice/Avatar", "\u0430lice/avatar", "alice/avat\u0430r",
             "alice/" + "a" * 65, "a" * 65 + "/x", "alice/", "/avatar", "alice/a/b", "alice/..", "alice/.hidden",
             "alice/a..b", "alice/ava tar", "alice\\avatar", "alice/%2e%2e", "alice/avatar\x00"]
BAD_VERSIONS = ["../1", "1.0.0/../x", "", "1" * 65, ".1", "1..0", "1.0\u0660", "1 0"]


def test_d5_bad_names_are_400_name_invalid(server, publisher):
    before, audited = state(server), len(refusals(server, "NAME_INVALID"))
    with server.client() as c:
        for name in BAD_NAMES:
            r = c.post("/api/v1/uploads", json={"name": name, "version": "1.0.0", "size": 10})
            err = error(r, "NAME_INVALID", 400)
            assert err["detail"]["field"] in ("name", "owner", "body.name"), (name, err)
        for version in BAD_VERSIONS:
            r = c.post("/api/v1/uploads", json={"name": "alice/avatar", "version": version, "size": 10})
            error(r, "NAME_INVALID", 400)
        for path in ("Alice/avatar", "alice/a..b", "alice/\u0430"):
            error(c.get(f"/api/v1/packages/{path}"), "NAME_INVALID", 400)
        error(c.get("/api/v1/packages/alice/avatar/%2e%2e"), "NAME_INVALID", 400)
        error(c.get("/api/v1/packages/alice/avatar/%2e%2e/download"), "NAME_INVALID", 400)
        # an encoded slash becomes another path segment: no route, nothing served
        error(c.get("/api/v1/packages/alice/avatar/..%2f..%2fetc/download"), "NAME_UNKNOWN", 404)
    assert state(server) == before
    # each refused upload (not the reads) is one audit line naming the account, route and reason
    lines = refusals(server, "NAME_INVALID")[audited:]
    assert len(lines) == len(BAD_NAMES) + len(BAD_VERSIONS)
    assert {(x["actor"], x["detail"]["route"], x["detail"]["status"]) for x in lines} == {
        ("admin", "/api/v1/uploads", 400)}


def test_d5_mixed_case_cannot_duplicate_a_published_name(server, publisher, sample_package, tmp_path):
    name = unique()
    assert publisher.publish(publisher.package(sample_package, tmp_path, name), name).status_code == 201
    before, audited = state(server), len(refusals(server, "NAME_INVALID"))
    with server.client() as c:
        r = c.post("/api/v1/uploads", json={"name": name.upper(), "version": "1.0.0", "size": 10})
        error(r, "NAME_INVALID", 400)
    assert state(server) == before
    assert len(refusals(server, "NAME_INVALID")) == audited + 1


# --- D9: limits, sizes and digests -----------------------------------------------------------


def test_d9_package_over_the_per_file_limit_is_refused_before_any_body(server, publisher):
    before, audited = state(server), len(refusals(server, "SIZE_INVALID"))
    name = unique()
    with server.client() as c:
        r = c.post("/api/v1/uploads", json={"name": name, "version": "1.0.0", "size": SHARED_MAX_PACKAGE + 1})
        err = error(r, "SIZE_INVALID", 400)
        assert err["detail"]["limit"] == "registry_max_package_bytes"
        assert err["detail"]["maximum"] == SHARED_MAX_PACKAGE
        assert str(SHARED_MAX_PACKAGE) in err["message"]
    assert state(server) == before
    (line,) = refusals(server, "SIZE_INVALID")[audited:]
    assert line["actor"] == "admin" and str(SHARED_MAX_PACKAGE) in line["detail"]["reason"]


def test_d9_owner_over_the_per_owner_limit_is_refused(server, publisher, sample_package, tmp_path):
    name = unique()
    r = publisher.publish(publisher.package(sample_package, tmp_path, name), name)
    assert r.status_code == 201
    used = r.json()["size"]
    before, audited = state(server), len(refusals(server, "SIZE_INVALID"))
    with server.client() as c:
        r = c.post("/api/v1/uploads", json={"name": name, "version": "2.0.0", "size": SHARED_MAX_OWNER - used + 1})
        err = error(r, "SIZE_INVALID", 400)
        assert err["detail"]["limit"] == "registry_max_owner_bytes" and err["detail"]["used"] == used
        # the same size under another owner is fine (the limit is per owner)
        ok = c.post("/api/v1/uploads", json={"name": unique(), "version": "2.0.0", "size": SHARED_MAX_OWNER - used + 1})
        assert ok.status_code == 202
        assert c.delete(ok.json()["location"]).status_code == 204
    assert state(server) == before
    assert len(refusals(server, "SIZE_INVALID")) == audited + 1


def test_d9_chunk_over_its_bound_is_refused_before_the_body_is_read(server, publisher):
    """A PATCH declaring more than one chunk may carry gets its 400 while the client has sent
    only headers: the server never waits for (or reads) the body."""
    with server.client() as c:
        location = c.post("/api/v1/uploads", json={"name": unique(), "version": "1.0.0", "size": 12 << 20}).json()[
            "location"]
    n = 1 << 30
    request = (f"PATCH {location} HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer {server.token}\r\n"
               f"Content-Range: bytes 0-{n - 1}/{n}\r\nContent-Length: {n}\r\n\r\n").encode()
    with socket.create_connection(("127.0.0.1", server.port), timeout=30) as s:
        s.sendall(request)
        s.sendall(b"x" * 1000)  # a little of the body, nowhere near the declared length
        reply = b""
        while b"registry_max" not in reply and len(reply) < 65536:
            more = s.recv(65536)
            if not more:
                break
            reply += more
        reply = reply.decode("latin-1")
    assert reply.startswith("HTTP/1.1 400"), reply
    assert "SIZE_INVALID" in reply and "registry_max_chunk_bytes" in reply
    with server.client() as c:
        assert c.get(location).json()["offset"] == 0
        c.delete(location)


def test_d9_body_longer_than_its_content_range_is_refused_and_undone(server, publisher, sample_package, tmp_path):
    name = unique()
    data = publisher.package(sample_package, tmp_path, name)
    before, audited = state(server), len(refusals(server, "SIZE_INVALID"))
    with server.client() as c:
        location = c.post("/api/v1/uploads", json={"name": name, "version": "1.0.0", "size": len(data)}).json()[
            "location"]
        r = c.patch(location, content=data[:2000], headers={"Content-Range": f"bytes 0-999/{len(data)}"})
        error(r, "SIZE_INVALID", 400)
        assert c.get(location).json()["offset"] == 0  # nothing of the refused chunk was kept
        staged = server.data_dir / "uploads" / location.rsplit("/", 1)[1]
        assert staged.stat().st_size == 0
        # Content-Length disagreeing with Content-Range, and a range total that is not the upload's size
        r = c.patch(location, content=data[:500], headers={"Content-Range": f"bytes 0-999/{len(data)}"})
        error(r, "SIZE_INVALID", 400)
        r = c.patch(location, content=data[:1000], headers={"Content-Range": f"bytes 0-999/{len(data) + 1}"})
        error(r, "SIZE_INVALID", 400)
        assert c.get(location).json()["offset"] == 0 and staged.stat().st_size == 0
        c.delete(location)
    assert state(server) == before
    lines = refusals(server, "SIZE_INVALID")[audited:]
    assert [(x["detail"]["method"], x["detail"]["route"]) for x in lines] == [("PATCH", location)] * 3


def test_d9_digest_mismatch_is_400_digest_invalid(server, publisher, sample_package, tmp_path):
    name = unique()
    data = publisher.package(sample_package, tmp_path, name)
    before, audited = state(server), len(refusals(server, "DIGEST_INVALID"))
    with server.client() as c:
        r = helpers.upload(c, data, name, "1.0.0", digest=f"sha256:{sha256(data + b'x')}")
        error(r, "DIGEST_INVALID", 400)
        location = r.request.url.path
        error(c.put(location, params={"digest": "md5:abc"}), "DIGEST_INVALID", 400)
        # the upload is kept (the right digest still finalises it) until the client decides
        assert c.get(location).json()["offset"] == len(data)
        c.delete(location)
    assert state(server) == before
    assert len(refusals(server, "DIGEST_INVALID")) == audited + 2


def test_out_of_order_chunk_is_416_with_the_offset(server, publisher, sample_package, tmp_path):
    name = unique()
    data = publisher.package(sample_package, tmp_path, name)
    with server.client() as c:
        location = c.post("/api/v1/uploads", json={"name": name, "version": "1.0.0", "size": len(data)}).json()[
            "location"]
        r = c.patch(location, content=data[:1000], headers={"Content-Range": f"bytes 0-999/{len(data)}"})
        assert r.status_code == 202 and r.json() == {"offset": 1000}
        gap = c.patch(location, content=data[2000:3000], headers={"Content-Range": f"bytes 2000-2999/{len(data)}"})
        err = error(gap, "BLOB_UPLOAD_INVALID", 416)
        assert err["detail"]["offset"] == 1000 and gap.headers["Range"] == "bytes=0-999"
        again = c.patch(location, content=data[:1000], headers={"Content-Range": f"bytes 0-999/{len(data)}"})
        error(again, "BLOB_UPLOAD_INVALID", 416)
        incomplete = c.put(location, params={"digest": f"sha256:{sha256(data)}"})
        assert error(incomplete, "BLOB_UPLOAD_INVALID", 400)["detail"] == {"offset": 1000, "size": len(data)}
        rest = c.patch(location, content=data[1000:],
                       headers={"Content-Range": f"bytes 1000-{len(data) - 1}/{len(data)}"})
        assert rest.status_code == 202
        assert c.put(location, params={"digest": f"sha256:{sha256(data)}"}).status_code == 201


# --- D10: immutability ---------------------------------------------------------------------


def test_d10_other_bytes_for_a_published_version_are_409_and_identical_is_a_no_op(server, publisher,
                                                                                   sample_package, tmp_path):
    name = unique()
    first = publisher.package(sample_package, tmp_path, name, now=dt.datetime(2026, 1, 1, tzinfo=dt.UTC))
    other = publisher.package(sample_package, tmp_path, name, now=dt.datetime(2026, 1, 2, tzinfo=dt.UTC))
    assert first != other
    published = publisher.publish(first, name)
    assert published.status_code == 201
    before = state(server)
    err = error(publisher.publish(other, name), "VERSION_EXISTS", 409)
    assert err["detail"] == {"name": name, "version": "1.0.0"}
    assert state(server) == before
    (line,) = helpers.audit_lines(server, action="request.refused", package=name)
    assert (line["version"], line["detail"]["code"], line["detail"]["status"]) == ("1.0.0", "VERSION_EXISTS", 409)
    again = publisher.publish(first, name)
    assert again.status_code == 201 and again.json() == published.json()
    assert state(server) == before
    # the stored (countersigned) bytes re-uploaded are the same version too
    with server.client() as c:
        stored = c.get(f"/api/v1/packages/{name}/1.0.0/download", follow_redirects=True).content
    assert publisher.publish(stored, name).json() == published.json()
    # a yanked version stays reserved
    with server.client() as c:
        assert c.post(f"/api/v1/packages/{name}/1.0.0/yank", json={"reason": "broken"}).status_code == 200
    before = state(server)
    error(publisher.publish(other, name), "VERSION_EXISTS", 409)
    assert state(server) == before


# --- signatures ------------------------------------------------------------------------------


def test_a_package_signed_by_an_unregistered_key_is_403_denied(server, publisher, sample_package, tmp_path):
    name = unique()
    stranger = PrivateKey.generate("ed25519")
    data = helpers.signed_copy(sample_package, tmp_path / "s.arf", stranger, name, "1.0.0").read_bytes()
    before = state(server)
    with server.client() as c:
        err = error(helpers.upload(c, data, name, "1.0.0"), "DENIED", 403)
    assert err["detail"]["keyids"] == [stranger.keyid]
    assert state(server) == before


def test_a_package_signed_for_another_name_or_version_is_refused(server, publisher, sample_package, tmp_path):
    name = unique()
    data = publisher.package(sample_package, tmp_path, name, "1.0.0")
    before = state(server)
    with server.client() as c:
        err = error(helpers.upload(c, data, name, "2.0.0"), "MANIFEST_INVALID", 400)
        assert err["detail"]["signed"] == f"{name}@1.0.0"
        error(helpers.upload(c, data, unique(), "1.0.0"), "MANIFEST_INVALID", 400)
    assert state(server) == before


def tamper(data: bytes, entry: str, crc_too: bool) -> bytes:
    """Flip the last byte of `entry`'s data; with `crc_too`, fix its CRC-32 in the local header and
    the central directory, so only the signed manifest's sha256 can notice."""
    import io
    import struct
    import zlib

    with zipfile.ZipFile(io.BytesIO(data)) as z:
        info = z.getinfo(entry)
        body = z.read(entry)
    out = bytearray(data)
    name_len, extra_len = struct.unpack_from("<HH", out, info.header_offset + 26)
    start = info.header_offset + 30 + name_len + extra_len
    out[start + len(body) - 1] ^= 1
    if crc_too:
        crc = zlib.crc32(bytes(out[start:start + len(body)]))
        struct.pack_into("<I", out, info.header_offset + 14, crc)
        cd = out.rfind(entry.encode()) - 46  # the central directory record: its name follows 46 bytes
        assert out[cd:cd + 4] == b"PK\x01\x02"
        struct.pack_into("<I", out, cd + 16, crc)
    return bytes(out)


def test_tampered_and_unsigned_packages_are_refused(server, publisher, sample_package, tmp_path):
    name = unique()
    data = publisher.package(sample_package, tmp_path, name)
    before = state(server)
    with server.client() as c:
        err = error(helpers.upload(c, tamper(data, "data/skeleton_ibm.bin", crc_too=False), name, "1.0.0"),
                    "MANIFEST_INVALID", 400)
        assert err["detail"]["problems"][0]["code"] == "corrupt_entry"
        err = error(helpers.upload(c, tamper(data, "data/skeleton_ibm.bin", crc_too=True), name, "1.0.0"),
                    "MANIFEST_INVALID", 400)
        assert err["detail"]["error"] == "hash_mismatch" and err["detail"]["entry"] == "data/skeleton_ibm.bin", err
        err = error(helpers.upload(c, sample_package.read_bytes(), name, "1.0.0"), "MANIFEST_INVALID", 400)
        assert err["detail"]["error"] == "not_signed", err
        err = error(helpers.upload(c, b"PK\x05\x06" + bytes(18), name, "1.0.0"), "MANIFEST_INVALID", 400)
    assert state(server) == before


# --- E5: concurrent publishes of one version ------------------------------------------------------


@pytest.mark.slow
def test_e5_twenty_concurrent_publishes_of_one_version_exactly_one_wins(server, publisher, sample_package, tmp_path):
    name = unique()
    packages = [publisher.package(sample_package, tmp_path, name, now=dt.datetime(2026, 1, 1, 0, 0, i, tzinfo=dt.UTC))
                for i in range(20)]
    assert len({sha256(p) for p in packages}) == 20
    results: list = [None] * 20
    go = threading.Barrier(20)
    blobs_before = helpers.blob_listing(server)

    def publish(i: int) -> None:
        go.wait()
        with server.client() as c:
            results[i] = helpers.upload(c, packages[i], name, "1.0.0", chunk=256 * 1024)

    threads = [threading.Thread(target=publish, args=(i,)) for i in range(20)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    codes = sorted(r.status_code for r in results)
    assert codes == [201] + [409] * 19, [r.text for r in results if r.status_code not in (201, 409)]
    winner = next(i for i, r in enumerate(results) if r.status_code == 201)
    won = results[winner].json()
    assert won["uploadSha256"] == sha256(packages[winner])
    new_blobs = set(helpers.blob_listing(server)) - set(blobs_before)
    assert len(new_blobs) == 1 and won["sha256"] in next(iter(new_blobs))  # the losers' blobs are gone
    with server.client() as c:
        stored = c.get(f"/api/v1/packages/{name}/1.0.0/download", follow_redirects=True).content
        assert sha256(stored) == won["sha256"]
        assert len(c.get(f"/api/v1/packages/{name}").json()["versions"]) == 1
    # the stored package is the winner's bytes plus the registry's countersignature
    from arfsec.security import check_package

    result = check_package(stored)
    assert result.valid and {s.keyid for s in result.signatures} >= {publisher.key.keyid}
    import io

    from arfsec.security import ENVELOPE_PATH

    with zipfile.ZipFile(io.BytesIO(packages[winner])) as z:
        tail = z.getinfo(ENVELOPE_PATH).header_offset
    assert stored[:tail] == packages[winner][:tail]


# --- F8 at the source: a package naming bytes outside itself is not published -----------------


@pytest.mark.slow
def test_f8_a_package_referencing_another_package_is_refused(server, publisher, sample_package, tmp_path):
    """The only reference an ARF document can make outside its package is a URL data item; strict
    validation refuses it, so the registry never lists a package a pull would have to resolve."""
    import json

    from arfsec.container import ZipReader
    from arfsec.security import sign_package
    from arfsec.security.dsse import ENVELOPE_PATH
    from tests.security.helpers import write_entries

    name = unique()
    with ZipReader(sample_package) as r:
        entries = {n: r.read(n) for n in r.names() if n != ENVELOPE_PATH}
    doc = json.loads(entries["arf.json"])
    doc["data"].append({"id": max(d["id"] for d in doc["data"]) + 1, "name": "component", "type": "model/gltf-binary",
                        "uri": f"{server.url}/api/v1/packages/alice/component/1.0.0/download"})
    entries["arf.json"] = json.dumps(doc).encode()
    pkg = write_entries(tmp_path / "ref.arf", entries)
    sign_package(pkg, publisher.key, name=name, version="1.0.0")
    before = state(server)
    err = error(publisher.publish(pkg.read_bytes(), name), "MANIFEST_INVALID", 400)
    assert "external uri" in err["message"]
    assert state(server) == before
