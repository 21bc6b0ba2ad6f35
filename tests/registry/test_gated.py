"""Gated packages, download licences and the policy engine on the server, against the real
server on both engine pairs: every refusal names its rule, is audited, and moves nothing."""

from __future__ import annotations

import pytest

from arfsec import Package
from arfsec.policy import AccessSettings, Claims, decide, default_policy
from registry import db as regdb
from tests.registry import helpers
from tests.registry.people import Person, error


@pytest.fixture
def gated(server, alice, sample_package, tmp_path):
    name, data = alice.package(sample_package, tmp_path, "gated")
    r = alice.publish(data, name, visibility="gated")
    assert r.status_code == 201, r.text
    return name, r.json()


def _download(person: Person | None, server, name: str, version: str = "1.0.0"):
    with (person.client() if person else server.client(None)) as c:
        return c.get(f"/api/v1/packages/{name}/{version}/download", follow_redirects=True)


def test_a_gated_download_is_refused_by_rule_until_approval_and_licence(server, alice, bob, gated):
    name, v = gated
    with server.client(None) as c:  # a gated package is visible: its page, its versions
        assert c.get(f"/api/v1/packages/{name}").json()["visibility"] == "gated"
    before = helpers.state(server)
    r = _download(bob, server, name)
    assert r.status_code == 403 and error(r)["code"] == "DENIED"
    assert error(r)["detail"]["rule"] == "gated-avatar" and error(r)["detail"]["action"] == "download"
    assert "gated" in error(r)["detail"]["reason"]
    assert helpers.audit_lines(server, action="access.denied", actor=bob.name, package=name,
                               detail__rule="gated-avatar")[0]["digest"] == f"sha256:{v['sha256']}"
    with bob.client() as c:  # no licence before the owner approves
        r = c.post(f"/api/v1/packages/{name}/1.0.0/licences", json={"days": 3})
        assert r.status_code == 403 and error(r)["detail"]["rule"] == "gated-needs-approval"
        r = c.get(f"/api/v1/packages/{name}/1.0.0/entries/arf.json")
        assert r.status_code == 403 and error(r)["detail"]["rule"] == "gated-avatar"
    assert helpers.state(server) == before
    with bob.client() as c:
        r = c.post(f"/api/v1/access/{name}/requests", json={"message": "for my VTuber show"})
        assert r.status_code == 201 and r.json()["requests"][0]["status"] == "pending"
    with alice.client() as c:
        listed = c.get(f"/api/v1/access/{name}").json()["requests"]
        assert [(x["user"], x["status"], x["message"]) for x in listed] == [(bob.name, "pending", "for my VTuber show")]
        assert c.post(f"/api/v1/access/{name}/requests/{bob.name}/approve").json()["requests"][0][
            "status"] == "approved"
    assert _download(bob, server, name).status_code == 403  # approved, but no licence yet
    with bob.client() as c:
        lic = c.post(f"/api/v1/packages/{name}/1.0.0/licences", json={"days": 3})
        assert lic.status_code == 201, lic.text
        lic = lic.json()
        assert lic["id"].startswith("lic_") and lic["live"] is True
    got = _download(bob, server, name)
    assert got.status_code == 200 and helpers.sha256(got.content) == v["sha256"]
    assert helpers.audit_lines(server, action="licence.issue", detail__licence=lic["id"], actor=bob.name)
    with alice.client() as c:  # the owner sees the licence and revokes it
        assert [x["id"] for x in c.get("/api/v1/licences").json()["licences"]] == [lic["id"]]
        assert c.post(f"/api/v1/licences/{lic['id']}/revoke").json()["revoked"] is True
    r = _download(bob, server, name)
    assert r.status_code == 403 and error(r)["detail"]["rule"] == "gated-avatar"
    assert helpers.audit_lines(server, action="licence.revoke", detail__licence=lic["id"], actor=alice.name)
    with bob.client() as c:
        assert c.get("/api/v1/licences").json()["licences"][0]["live"] is False


def test_an_expired_licence_stops_downloads_at_once(server, alice, bob, gated):
    name, _v = gated
    with alice.client() as c:
        c.post(f"/api/v1/access/{name}/members", json={"user": bob.name, "role": "allow"})
    with bob.client() as c:
        lic = c.post(f"/api/v1/packages/{name}/1.0.0/licences", json={"days": 1}).json()
    with alice.client() as c:  # take bob off the allow list: only the licence is left
        c.delete(f"/api/v1/access/{name}/members/allow/{bob.name}")
    assert _download(bob, server, name).status_code == 200
    database = regdb.Database(server.database or regdb.sqlite_url(server.data_dir))
    try:  # the day passes
        with database.write() as conn:
            conn.execute(regdb.licences.update().where(regdb.licences.c.id == lic["id"])
                         .values(expires_at="2000-01-01T00:00:00.000000Z"))
    finally:
        database.dispose()
    r = _download(bob, server, name)
    assert r.status_code == 403 and error(r)["detail"]["rule"] == "gated-avatar"


def test_a_rejected_request_gets_no_licence(server, alice, bob, gated):
    name, _v = gated
    with bob.client() as c:
        c.post(f"/api/v1/access/{name}/requests", json={})
    with alice.client() as c:
        assert c.post(f"/api/v1/access/{name}/requests/{bob.name}/reject").status_code == 200
    assert helpers.audit_lines(server, action="access.reject", package=name, detail__user=bob.name)
    before = helpers.state(server)
    with bob.client() as c:
        r = c.post(f"/api/v1/packages/{name}/1.0.0/licences", json={"days": 3})
    assert r.status_code == 403 and error(r)["detail"]["rule"] == "gated-needs-approval"
    assert helpers.state(server) == before


def test_only_managers_approve_and_nobody_revokes_anothers_licence(server, alice, bob, gated):
    name, _v = gated
    mallory = Person.create(server, "mallory")
    with bob.client() as c:
        c.post(f"/api/v1/access/{name}/requests", json={})
    with mallory.client() as c:
        r = c.post(f"/api/v1/access/{name}/requests/{bob.name}/approve")
        assert r.status_code == 403 and error(r)["code"] == "DENIED"
    with alice.client() as c:
        c.post(f"/api/v1/access/{name}/requests/{bob.name}/approve")
    with bob.client() as c:
        lic = c.post(f"/api/v1/packages/{name}/1.0.0/licences", json={"days": 3}).json()
    before = helpers.state(server)
    with mallory.client() as c:
        r = c.post(f"/api/v1/licences/{lic['id']}/revoke")
        assert r.status_code == 404 and error(r)["code"] == "NAME_UNKNOWN"
    assert helpers.state(server) == before


# --- the policy table, replayed through HTTP -------------------------------------------------


@pytest.fixture(scope="module")
def sample_metadata(sample_package):
    with Package.open(sample_package) as pkg:
        return pkg.document.metadata


def test_the_servers_answers_are_the_engines_decisions(server, alice, sample_package, sample_metadata, tmp_path):
    """requester x avatar x action: the server's status and rule match `arfsec.policy.decide`
    with the facts the server derives (a private package the requester cannot see: 404)."""
    requesters = {"anonymous": None, "minor": Person.create(server, "minor", verified_age=15),
                  "adult": Person.create(server, "adult", verified_age=30), "owner": alice,
                  "licensee": Person.create(server, "lena", verified_age=28),
                  "other": Person.create(server, "olga")}
    adult = requesters["adult"]
    assert adult is not None
    avatars = {}
    for mode in ("public", "private", "gated"):
        name, data = alice.package(sample_package, tmp_path, f"table-{mode}")
        assert alice.publish(data, name, visibility=mode).status_code == 201
        with alice.client() as c:  # the adult is on every allow list, as in tests/policy/test_table.py
            c.post(f"/api/v1/access/{name}/members", json={"user": adult.name, "role": "allow"})
        avatars[mode] = name
    lena = requesters["licensee"]
    assert lena is not None
    with lena.client() as c:
        assert c.post(f"/api/v1/access/{avatars['gated']}/requests", json={}).status_code == 201
    with alice.client() as c:
        assert c.post(f"/api/v1/access/{avatars['gated']}/requests/{lena.name}/approve").status_code == 200
    for mode in ("public", "gated"):
        with lena.client() as c:
            assert c.post(f"/api/v1/packages/{avatars[mode]}/1.0.0/licences", json={"days": 2}).status_code == 201
    policy = default_policy()
    rows = 0
    for who, person in requesters.items():
        for mode, name in avatars.items():
            allow = [adult.name]
            settings = AccessSettings(mode=mode, owner=alice.name, allow=allow)  # type: ignore[arg-type]
            claims = Claims() if person is None else Claims(
                subject=person.name, verified_age={"minor": 15, "adult": 30, "licensee": 28}.get(who),
                licenses=[sample_metadata.id] if who == "licensee" and mode != "private" else [])
            for action, path in (("read-metadata", f"/api/v1/packages/{name}/1.0.0"),
                                 ("download", f"/api/v1/packages/{name}/1.0.0/download")):
                expected = decide(policy, sample_metadata, settings, claims, action)
                with (person.client() if person else server.client(None)) as c:
                    r = c.get(path, follow_redirects=True)
                rows += 1
                if expected.allowed:
                    assert r.status_code == 200, (who, mode, action, r.text)
                elif expected.rule == "private-avatar":
                    assert r.status_code == 404 and error(r)["code"] == "NAME_UNKNOWN", (who, mode, action)
                else:
                    assert r.status_code == 403, (who, mode, action, r.text)
                    assert error(r)["detail"]["rule"] == expected.rule, (who, mode, action)
    assert rows == 36


def _rated_copy(sample, out, rating: str):
    """The sample with `metadata.contentRating` set (an unsigned package, to be signed)."""
    import json

    from arfsec.container import ZipReader, ZipWriter, canonical_order

    with ZipReader(sample) as r, out.open("wb") as f:
        w = ZipWriter(f)
        for n in canonical_order(list(r.names())):
            data = r.read(n)
            if n == "arf.json":
                doc = json.loads(data)
                doc["metadata"]["contentRating"] = rating
                data = json.dumps(doc).encode()
            w.add(n, data, compress=False)
        w.close()
    return out


def test_verified_age_comes_from_the_account_and_only_an_admin_sets_it(server, alice, sample_package, tmp_path):
    rated = _rated_copy(sample_package, tmp_path / "rated.arf", "R18")
    name = f"{alice.name}/rated"
    data = helpers.signed_copy(rated, tmp_path / "rated-signed.arf", alice.key, name, "1.0.0").read_bytes()
    assert alice.publish(data, name).status_code == 201
    teen = Person.create(server, "teen", verified_age=16)
    grown = Person.create(server, "grown", verified_age=30)
    for person, status in ((teen, 403), (grown, 200)):
        r = _download(person, server, name)
        assert r.status_code == status, (person.name, r.text)
    r = _download(teen, server, name)
    assert error(r)["detail"]["rule"] == "adult-content-needs-verified-adult"
    with teen.client() as c:  # the client cannot assert an age: no claim travels with a request
        r = c.patch(f"/api/v1/users/{teen.name}", json={"verifiedAge": 40})
        assert r.status_code == 403 and error(r)["code"] == "DENIED"
    with server.client() as c:  # years later, an administrator verifies the new age
        assert c.patch(f"/api/v1/users/{teen.name}", json={"verifiedAge": 18}).json()["verifiedAge"] == 18
    assert helpers.audit_lines(server, action="user.verified-age", detail__user=teen.name, detail__verifiedAge=18)
    assert _download(teen, server, name).status_code == 200
