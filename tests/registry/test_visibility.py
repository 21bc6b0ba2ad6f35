"""Private packages are invisible to everyone without access, on every route and in every TUF
metadata file they can read (SECURITY.md 10 D6; docs/format-decisions.md, "Private
packages"); owners, maintainers and the allow list see and pull them through TUF."""

from __future__ import annotations

import json
import os
import re
from typing import Any

import httpx
import pytest

from tests.registry import helpers
from tests.registry.people import Person, error


@pytest.fixture
def secret(server, alice, sample_package, tmp_path):
    """alice's private package: (name, version, version object)."""
    short = f"hidden{os.urandom(4).hex()}"
    version = f"7.3.{int.from_bytes(os.urandom(2), 'big')}"
    name, data = alice.package(sample_package, tmp_path, short, version)
    r = alice.publish(data, name, version, visibility="private")
    assert r.status_code == 201, r.text
    v = r.json()
    assert v["targetPath"].startswith("_p/p-") and short not in v["targetPath"]
    return name, version, v


def _secrets(name: str, version: str, v: dict[str, Any]) -> dict[str, str]:
    return {"name": name.split("/", 1)[1], "version": version, "sha256": v["sha256"],
            "uploadSha256": v["uploadSha256"], "targetPath": v["targetPath"]}


def _fill(template: str, values: dict[str, str]) -> str:
    return re.sub(r"\{([a-z_]+)(?::path)?\}", lambda m: values[m.group(1)], template)


def _walk(server, token: str | None, values: dict[str, str],
          schema: dict[str, Any]) -> list[tuple[str, str, httpx.Response]]:
    out = []
    bodies = {"post": {"name": "x", "reason": "x", "days": 1, "scopes": ["read"], "user": "x", "message": "x",
                       "publicKeyPem": "x", "version": "1", "size": 1},
              "put": {"visibility": "public"}, "patch": {"verifiedAge": 1}}
    with server.client(token) as c:
        for template, methods in schema["paths"].items():
            path = _fill(template, values)
            for method in methods:
                r = c.request(method.upper(), path, json=bodies.get(method), params={"q": values["q"]}
                              if template.endswith("/search") else None)
                out.append((method, path, r))
    return out


def _leaks(r: httpx.Response, secrets: dict[str, str], asked: str) -> list[str]:
    text = r.text + json.dumps(dict(r.headers))
    return [k for k, s in secrets.items() if s in text and s not in asked]


@pytest.mark.parametrize("who", ["anonymous", "bob"])
def test_d6_every_route_hides_a_private_package(server, alice, bob, secret, who):
    name, version, v = secret
    owner, short = name.split("/")
    role = v["targetPath"].split("/")[1]
    token = None if who == "anonymous" else bob.token
    with server.client(None) as c:
        schema = c.get("/api/v1/openapi.json").json()
    base = {"owner": owner, "version": version, "entry": "arf.json", "upload_id": "0" * 32,
            "keyid": alice.key.keyid, "licence_id": "lic_" + "0" * 24, "user": bob.name, "role": "allow",
            "token_id": "999999", "q": short}
    hidden = {**base, "name": short, "filename": f"1.{role}.json",
              "path": f"{v['targetPath'].rsplit('/', 1)[0]}/{v['sha256']}.{version}.arf"}
    missing = {**base, "name": "never" + short[6:], "filename": f"1.p-{'0' * 32}.json",
               "path": f"_p/p-{'0' * 32}/{v['sha256']}.{version}.arf"}
    before = helpers.state(server)
    seen = _walk(server, token, hidden, schema)
    twins = _walk(server, token, missing, schema)
    assert len(seen) >= 30  # every route of the schema
    secrets = _secrets(name, version, v)
    for (method, path, r), (_m, _p, twin) in zip(seen, twins, strict=True):
        assert r.status_code < 500, (method, path, r.text)
        assert _leaks(r, secrets, path) == [], (method, path, r.status_code, r.text[:300])
        # what a private package answers is what a package that does not exist answers
        assert r.status_code == twin.status_code, (method, path, r.text, twin.text)
        if r.status_code >= 400 and twin.headers.get("content-type", "").startswith("application/json"):
            assert error(r)["code"] == error(twin)["code"], (method, path)
    assert helpers.state(server) == before
    # the exact digest URL (the consistent-snapshot target) is 404 and audited
    with server.client(token) as c:
        r = c.get("/tuf/targets/" + hidden["path"])
        assert r.status_code == 404 and error(r)["code"] == "BLOB_UNKNOWN"
        r = c.get(f"/api/v1/packages/{name}/{version}/download")
        assert r.status_code == 404 and error(r)["code"] == "NAME_UNKNOWN"
    assert helpers.audit_lines(server, action="access.hidden", package=name, actor=None if token is None else bob.name)


def test_d6_the_tuf_metadata_others_can_read_never_names_a_private_package(server, alice, bob, secret):
    name, version, v = secret
    secrets = _secrets(name, version, v)
    del secrets["targetPath"]  # its role name is public (opaque); its name, version and digests are not
    role = v["targetPath"].split("/")[1]
    with server.client(bob.token) as c:
        ts = c.get("/tuf/metadata/timestamp.json")
        snap_v = ts.json()["signed"]["meta"]["snapshot.json"]["version"]
        snap = c.get(f"/tuf/metadata/{snap_v}.snapshot.json")
        files = [ts, snap]
        for meta, info in snap.json()["signed"]["meta"].items():
            r = c.get(f"/tuf/metadata/{info['version']}.{meta}")
            if meta.startswith("p-"):  # private roles (this test's and other tests')
                assert r.status_code == 404 and error(r)["code"] == "NAME_UNKNOWN", meta
                continue
            assert r.status_code == 200, meta
            files.append(r)
        assert f"{role}.json" in snap.json()["signed"]["meta"]
    for r in files:
        assert _leaks(r, secrets, "") == [], r.url
    with alice.client() as c:  # the owner reads the role, and it lists the target
        info = snap.json()["signed"]["meta"][f"{role}.json"]
        r = c.get(f"/tuf/metadata/{info['version']}.{role}.json")
        assert r.status_code == 200
        assert r.json()["signed"]["targets"][v["targetPath"]]["hashes"]["sha256"] == v["sha256"]


def test_private_packages_are_absent_from_search_except_for_those_with_access(server, alice, bob, secret):
    name, _version, _v = secret
    q = name.split("/")[1]
    with server.client(None) as c:
        assert c.get("/api/v1/search", params={"q": q}).json()["results"] == []
    with bob.client() as c:
        assert c.get("/api/v1/search", params={"q": q}).json()["results"] == []
    with alice.client() as c:
        hits = c.get("/api/v1/search", params={"q": q}).json()["results"]
        assert [h["name"] for h in hits] == [name] and hits[0]["visibility"] == "private"
        r = c.post(f"/api/v1/access/{name}/members", json={"user": bob.name, "role": "allow"})
        assert r.status_code == 200 and r.json()["allow"] == [bob.name]
    assert helpers.audit_lines(server, action="acl.add", package=name, detail__user=bob.name)
    with bob.client() as c:  # on the allow list, bob sees and downloads it
        assert [h["name"] for h in c.get("/api/v1/search", params={"q": q}).json()["results"]] == [name]
        assert c.get(f"/api/v1/packages/{name}").status_code == 200


def test_the_owner_pulls_a_private_package_through_its_delegated_role(server, alice, bob, secret, tmp_path):
    from arfsec.client.pull import pull_package
    from arfsec.client.session import Session, login
    from arfsec.errors import ArfError

    name, version, v = secret

    def session(person: Person, home: str) -> Session:
        login(server.url, person.token, b"correct horse battery", root=server.root_path.read_bytes(),
              home=tmp_path / home)
        return Session.open(server.url, lambda: b"correct horse battery", home=tmp_path / home)

    with session(alice, "alice-home") as s:
        result = s.read(lambda api: pull_package(api, s.index, name, version, tmp_path / "mine.arf"))
        assert result.sha256 == v["sha256"] and (tmp_path / "mine.arf").stat().st_size == v["size"]
        partial = s.read(lambda api: pull_package(api, s.index, name, version, tmp_path / "lod.arf",
                                                  lod=v["lods"][0]["lod"], asset=v["lods"][0]["asset"]))
        assert partial.partial
    with session(bob, "bob-home") as s, pytest.raises(ArfError) as e:
        s.read(lambda api: pull_package(api, s.index, name, version, tmp_path / "theirs.arf"))
    assert "not" in e.value.message and not (tmp_path / "theirs.arf").exists()


def test_a_public_package_cannot_become_private(server, alice, sample_package, tmp_path):
    name, data = alice.package(sample_package, tmp_path, "open")
    assert alice.publish(data, name).status_code == 201
    before = helpers.state(server)
    with alice.client() as c:
        r = c.put(f"/api/v1/access/{name}/visibility", json={"visibility": "private"})
    assert r.status_code == 400 and error(r)["code"] == "MANIFEST_INVALID" and "public signed index" in r.text
    _n, data2 = alice.package(sample_package, tmp_path, "open", "2.0.0")
    r = alice.publish(data2, name, "2.0.0", visibility="private")
    assert r.status_code == 400 and error(r)["code"] == "MANIFEST_INVALID"
    assert helpers.state(server) == before
