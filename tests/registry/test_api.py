"""The read side of the HTTP API on real uvicorn: registry info, keys, search, package and version
objects, yank, downloads with Range, one entry by name, the OpenAPI schema and the error shape."""

from __future__ import annotations

import io
import zipfile

import pytest

from arfsec.security import ENVELOPE_PATH
from tests.registry.helpers import sha256, unique


@pytest.fixture(scope="module")
def published(server, publisher, sample_package, tmp_path_factory):
    name = unique()
    data = publisher.package(sample_package, tmp_path_factory.mktemp("api"), name)
    r = publisher.publish(data, name)
    assert r.status_code == 201, r.text
    return name, data, r.json()


def test_registry_info_and_whoami(server, publisher):
    with server.client(None) as c:
        info = c.get("/api/v1/registry").json()
    assert info["apiVersion"] == 1 and info["tuf"] == {"metadataUrl": "/tuf/metadata/", "targetsUrl": "/tuf/targets/"}
    assert len(info["countersignKey"]["keyid"]) == 64 and "PUBLIC KEY" in info["countersignKey"]["publicKeyPem"]
    assert set(info["limits"]) == {"maxPackageBytes", "maxOwnerBytes", "chunkBytes"}
    with server.client() as c:
        assert c.get("/api/v1/whoami").json() == {"user": "admin", "scopes": ["admin", "publish", "pull"]}


def test_keys_are_listed_with_arfsec_key_ids(server, publisher):
    with server.client(None) as c:
        keys = c.get("/api/v1/keys", params={"user": "admin"}).json()["keys"]
        mine = [k for k in keys if k["keyid"] == publisher.key.keyid]
        assert mine and mine[0]["user"] == "admin" and mine[0]["revoked"] is False
        one = c.get(f"/api/v1/keys/{publisher.key.keyid}").json()
        assert one["publicKeyPem"] == publisher.key.public_key.to_pem().decode()
        assert c.get("/api/v1/keys/" + "0" * 64).status_code == 404
    with server.client() as c:  # registering again is idempotent
        r = c.post("/api/v1/keys", json={"name": "main", "publicKeyPem": publisher.key.public_key.to_pem().decode()})
        assert r.status_code == 201 and r.json()["keyid"] == publisher.key.keyid
        bad = c.post("/api/v1/keys", json={"name": "x", "publicKeyPem": "-----BEGIN PUBLIC KEY-----\nAAAA\n"})
        assert bad.status_code == 400 and bad.json()["errors"][0]["detail"]["field"] == "publicKeyPem"


def test_version_object_describes_the_stored_package(server, publisher, published):
    name, data, v = published
    assert v["name"] == name and v["version"] == "1.0.0" and v["uploadSha256"] == sha256(data)
    assert v["targetPath"] == f"{name}/1.0.0.arf" and v["yanked"] is False and v["yankReason"] is None
    roles = {s["role"]: s for s in v["signers"]}
    assert roles["publisher"] == {"keyid": publisher.key.keyid, "user": "admin", "registered": True,
                                  "role": "publisher"}
    assert roles["registry"]["keyid"] != publisher.key.keyid
    assert v["metadata"]["name"] and isinstance(v["metadata"]["licence"], dict)
    assert {lod["lod"] for lod in v["lods"]} and all(lod["bytes"] > 0 and lod["entries"] for lod in v["lods"])
    with server.client(None) as c:
        assert c.get(f"/api/v1/packages/{name}/1.0.0").json() == v
        listing = c.get(f"/api/v1/packages/{name}").json()
        assert listing["owner"] == name.split("/")[0] and listing["versions"] == [v]
        hits = c.get("/api/v1/search", params={"q": name.split("/")[0]}).json()["results"]
        assert hits == [{"name": name, "latest": "1.0.0", "description": None, "visibility": "public"}]
        assert c.get("/api/v1/search", params={"q": "no-such-avatar-anywhere"}).json() == {"results": []}
        assert c.get("/api/v1/search", params={"q": "%"}).status_code == 200
        assert c.get(f"/api/v1/packages/{name}/9.9.9").json()["errors"][0]["code"] == "NAME_UNKNOWN"


def test_download_whole_and_ranges(server, published):
    name, _data, v = published
    url = f"/api/v1/packages/{name}/1.0.0/download"
    with server.client(None) as c:
        whole = c.get(url, follow_redirects=True)
        assert whole.status_code == 200 and sha256(whole.content) == v["sha256"] and len(whole.content) == v["size"]
        if server.blobs is not None:
            assert c.get(url).status_code == 307
            return
        assert whole.headers["ETag"] == f'"sha256:{v["sha256"]}"' and "content-encoding" not in whole.headers
        part = c.get(url, headers={"Range": "bytes=100-199"})
        assert part.status_code == 206 and part.headers["Content-Range"] == f"bytes 100-199/{v['size']}"
        assert part.content == whole.content[100:200]
        tail = c.get(url, headers={"Range": "bytes=-22"})
        assert tail.status_code == 206 and tail.content == whole.content[-22:]
        opened = c.get(url, headers={"Range": f"bytes={v['size'] - 5}-"})
        assert opened.content == whole.content[-5:]
        bad = c.get(url, headers={"Range": f"bytes={v['size']}-"})
        assert bad.status_code == 416 and bad.headers["Content-Range"] == f"bytes */{v['size']}"


def test_tuf_target_url_serves_the_same_bytes_with_ranges(server, published):
    name, _data, v = published
    owner, pkg = name.split("/")
    with server.client(None) as c:
        r = c.get(f"/tuf/targets/{owner}/{pkg}/{v['sha256']}.1.0.0.arf")
        assert r.status_code == 200 and sha256(r.content) == v["sha256"]
        part = c.get(f"/tuf/targets/{owner}/{pkg}/{v['sha256']}.1.0.0.arf", headers={"Range": "bytes=0-9"})
        assert part.status_code == 206 and part.content == r.content[:10]
        assert c.get(f"/tuf/targets/{owner}/{pkg}/{'0' * 64}.1.0.0.arf").status_code == 404
        assert c.get(f"/tuf/targets/{owner}/{pkg}/1.0.0.arf").status_code == 404


def test_one_entry_by_name(server, published):
    name, _data, v = published
    with server.client(None) as c:
        whole = c.get(f"/api/v1/packages/{name}/1.0.0/download", follow_redirects=True).content
        with zipfile.ZipFile(io.BytesIO(whole)) as z:
            for entry in ("arf.json", ENVELOPE_PATH, v["lods"][0]["entries"][0]):
                r = c.get(f"/api/v1/packages/{name}/1.0.0/entries/{entry}")
                assert r.status_code == 200 and r.content == z.read(entry), entry
        missing = c.get(f"/api/v1/packages/{name}/1.0.0/entries/../arf.json")
        assert missing.status_code in (400, 404)
        r = c.get(f"/api/v1/packages/{name}/1.0.0/entries/no/such/entry")
        assert r.status_code == 404 and r.json()["errors"][0]["detail"]["entry"] == "no/such/entry"


def test_yank_keeps_the_version_downloadable_by_exact_version(server, publisher, sample_package, tmp_path):
    name = unique()
    assert publisher.publish(publisher.package(sample_package, tmp_path, name), name).status_code == 201
    with server.client() as c:
        r = c.post(f"/api/v1/packages/{name}/1.0.0/yank", json={"reason": "wrong rig"})
        assert r.status_code == 200 and r.json()["yanked"] is True and r.json()["yankReason"] == "wrong rig"
        assert c.get(f"/api/v1/packages/{name}/1.0.0/download", follow_redirects=True).status_code == 200
        hits = c.get("/api/v1/search", params={"q": name.split("/")[0]}).json()["results"]
        assert hits == [{"name": name, "latest": None, "description": None, "visibility": "public"}]
    with server.client(None) as c:
        r = c.post(f"/api/v1/packages/{name}/1.0.0/yank", json={"reason": "x"})
        assert r.status_code == 401


def test_errors_are_oci_shaped_everywhere(server):
    with server.client(None) as c:
        for r in (c.get("/no/such/route"), c.delete("/api/v1/registry"), c.get("/tuf/metadata/../keys"),
                  c.get("/tuf/metadata/0.root.json"), c.get("/tuf/metadata/1.bins-000.json.bak"),
                  c.post("/api/v1/uploads", content=b"{not json", headers={"Content-Type": "application/json"})):
            body = r.json()
            assert r.status_code >= 400 and set(body) == {"errors"}, r.text
            assert set(body["errors"][0]) == {"code", "message", "detail"}
    with server.client() as c:
        big = c.post("/api/v1/keys", content=b"{" + b" " * (128 << 10) + b"}",
                     headers={"Content-Type": "application/json"})
        assert big.status_code == 400 and big.json()["errors"][0]["detail"]["limit"] == "registry_max_json_body"


def test_openapi_schema_is_published(server):
    with server.client(None) as c:
        schema = c.get("/api/v1/openapi.json").json()
    assert schema["openapi"].startswith("3.")
    for path in ("/api/v1/uploads", "/api/v1/uploads/{upload_id}", "/api/v1/packages/{owner}/{name}/{version}/download",
                 "/tuf/metadata/{filename}"):
        assert path in schema["paths"]
