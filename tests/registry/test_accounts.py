"""Accounts, scoped tokens, namespaces and registered keys against the real server, on both
engine pairs (SECURITY.md 10 D1-D4): status, error code, the audit line, nothing else moved."""

from __future__ import annotations

import hashlib

from registry import db as regdb
from tests.registry import helpers
from tests.registry.people import error, upload


def test_user_create_prints_a_first_token_stored_only_as_its_hash(server, alice):
    with alice.client() as c:
        assert c.get("/api/v1/whoami").json() == {"user": alice.name, "scopes": ["read", f"publish:{alice.name}/*"]}
        tokens = c.get("/api/v1/tokens").json()["tokens"]
    assert len(tokens) == 1 and tokens[0]["current"] is True and "token" not in tokens[0]
    assert tokens[0]["expiresAt"] is not None
    state = helpers.state(server)
    digests = {row[2] for row in state["tokens"]}
    assert hashlib.sha256(alice.token.encode()).hexdigest() in digests
    assert not any(alice.token in str(row) for row in state["tokens"])
    assert helpers.audit_lines(server, action="user.create", detail__user=alice.name)
    with server.client() as c:
        users = {u["user"] for u in c.get("/api/v1/users").json()["users"]}
    assert alice.name in users


def test_only_an_admin_creates_or_lists_accounts(server, alice):
    before = helpers.state(server)
    with alice.client() as c:
        r = c.post("/api/v1/users", json={"name": "mallory"})
        assert r.status_code == 403 and error(r)["code"] == "DENIED"
        assert c.get("/api/v1/users").status_code == 403
        r = c.patch(f"/api/v1/users/{alice.name}", json={"verifiedAge": 40})  # no self-asserted age
        assert r.status_code == 403 and error(r)["code"] == "DENIED"
    assert helpers.state(server) == before


def test_signup_is_off_unless_the_server_enables_it(server):
    with server.client(None) as c:
        r = c.post("/api/v1/signup", json={"name": "walkin"})
    assert r.status_code == 403 and error(r)["code"] == "DENIED" and "sign-up is off" in error(r)["message"]


def test_signup_on_a_server_started_with_allow_signup(fresh):
    srv = fresh("--allow-signup").start()
    with srv.client(None) as c:
        r = c.post("/api/v1/signup", json={"name": "walkin"})
        assert r.status_code == 201, r.text
        token = r.json()["token"]
        assert c.post("/api/v1/signup", json={"name": "walkin"}).status_code == 409
        r = c.post("/api/v1/signup", json={"name": "sneaky", "admin": True})
        assert r.status_code == 400  # sign-up bodies have no admin member
    with srv.client(token) as c:
        assert c.get("/api/v1/whoami").json()["scopes"] == ["read", "publish:walkin/*"]
    assert helpers.audit_lines(srv, action="user.create", detail__signup=True)


def test_d2_a_read_token_cannot_publish_and_the_refusal_is_audited(server, alice, sample_package, tmp_path):
    with alice.client() as c:
        read_only = c.post("/api/v1/tokens", json={"scopes": ["read"], "name": "ci"}).json()["token"]
    name, data = alice.package(sample_package, tmp_path, "robot")
    before = helpers.state(server)
    r = alice.publish(data, name, token=read_only)
    assert r.status_code == 403 and error(r)["code"] == "DENIED"
    assert helpers.state(server) == before
    assert helpers.audit_lines(server, action="access.denied", actor=alice.name, package=name)


def test_d2_a_token_for_package_a_cannot_publish_package_b(server, alice, sample_package, tmp_path):
    with alice.client() as c:
        r = c.post("/api/v1/tokens", json={"scopes": [f"publish:{alice.name}/a"]})
        assert r.status_code == 201, r.text
        only_a = r.json()["token"]
    name_a, data_a = alice.package(sample_package, tmp_path, "a")
    name_b, data_b = alice.package(sample_package, tmp_path, "b")
    before = helpers.state(server)
    r = alice.publish(data_b, name_b, token=only_a)
    assert r.status_code == 403 and error(r)["code"] == "DENIED"
    assert helpers.state(server) == before
    assert helpers.audit_lines(server, action="access.denied", package=name_b)
    assert alice.publish(data_a, name_a, token=only_a).status_code == 201


def test_tokens_cannot_grant_more_than_their_own_scopes(server, alice, bob):
    with alice.client() as c:
        for scope in ("admin", f"publish:{bob.name}/*", "publish:*/*", "write"):
            r = c.post("/api/v1/tokens", json={"scopes": [scope]})
            assert r.status_code in (400, 403), (scope, r.text)
            assert error(r)["code"] in ("DENIED", "MANIFEST_INVALID", "NAME_INVALID")
        narrow = c.post("/api/v1/tokens", json={"scopes": ["read"]}).json()["token"]
    with bob.server.client(narrow) as c:  # a read token cannot mint a publish token
        r = c.post("/api/v1/tokens", json={"scopes": [f"publish:{alice.name}/*"]})
        assert r.status_code == 403 and error(r)["code"] == "DENIED"


def test_d3_bob_cannot_publish_under_alice_or_change_her_access(server, alice, bob, sample_package, tmp_path):
    name, data = alice.package(sample_package, tmp_path, "avatar")
    assert alice.publish(data, name).status_code == 201
    # bob signs a version 2 of alice's package with his own registered key
    out = tmp_path / "bob.arf"
    bob_data = helpers.signed_copy(sample_package, out, bob.key, name, "2.0.0").read_bytes()
    before = helpers.state(server)
    r = bob.publish(bob_data, name, "2.0.0")
    assert r.status_code == 403 and error(r)["code"] == "DENIED"
    with bob.client() as c:
        for method, path, body in (("PUT", f"/api/v1/access/{name}/visibility", {"visibility": "gated"}),
                                   ("POST", f"/api/v1/access/{name}/members", {"user": bob.name}),
                                   ("POST", f"/api/v1/packages/{name}/1.0.0/yank", {"reason": "mine now"})):
            r = c.request(method, path, json=body)
            assert r.status_code == 403 and error(r)["code"] == "DENIED", (path, r.text)
    assert helpers.state(server) == before
    assert helpers.audit_lines(server, action="access.denied", actor=bob.name, package=name)


def test_publish_trusts_only_the_publishing_accounts_keys(server, alice, bob, sample_package, tmp_path):
    # alice uploads a package signed by bob's (registered, but bob's) key
    name = f"{alice.name}/borrowed"
    data = helpers.signed_copy(sample_package, tmp_path / "x.arf", bob.key, name, "1.0.0").read_bytes()
    before = helpers.state(server)
    r = alice.publish(data, name)
    assert r.status_code == 403 and error(r)["code"] == "DENIED"
    assert helpers.state(server) == before


def test_a_revoked_registered_key_no_longer_publishes(server, alice, sample_package, tmp_path):
    with alice.client() as c:
        r = c.post(f"/api/v1/keys/{alice.key.keyid}/revoke")
        assert r.status_code == 200 and r.json()["revoked"] is True
    assert helpers.audit_lines(server, action="key.revoke", detail__keyid=alice.key.keyid)
    name, data = alice.package(sample_package, tmp_path, "late")
    before = helpers.state(server)
    r = alice.publish(data, name)
    assert r.status_code == 403 and error(r)["code"] == "DENIED"
    assert helpers.state(server) == before


def test_nobody_revokes_another_accounts_key(server, alice, bob):
    before = helpers.state(server)
    with bob.client() as c:
        r = c.post(f"/api/v1/keys/{alice.key.keyid}/revoke")
    assert r.status_code == 404 and error(r)["code"] == "NAME_UNKNOWN"
    assert helpers.state(server) == before


def test_d4_a_revoked_token_is_refused_at_once(server, alice):
    with alice.client() as c:
        made = c.post("/api/v1/tokens", json={"scopes": ["read"]}).json()
    with server.client(made["token"]) as c:
        assert c.get("/api/v1/whoami").status_code == 200
    with alice.client() as c:
        assert c.delete(f"/api/v1/tokens/{made['id']}").json()["revoked"] is True
    assert helpers.audit_lines(server, action="token.revoke", detail__tokenId=made["id"])
    with server.client(made["token"]) as c:
        r = c.get("/api/v1/whoami")
    assert r.status_code == 401 and error(r)["code"] == "UNAUTHORIZED"
    assert r.headers["www-authenticate"].startswith("Bearer")
    assert helpers.audit_lines(server, action="auth.failed", detail__route="/api/v1/whoami")


def test_d4_expired_tampered_and_foreign_tokens_are_401(server, alice):
    with alice.client() as c:
        made = c.post("/api/v1/tokens", json={"scopes": ["read"], "expiresInDays": 1}).json()
    database = regdb.Database(server.database or regdb.sqlite_url(server.data_dir))
    try:  # a day later: move its expiry into the past, as the clock would
        with database.write() as conn:
            conn.execute(regdb.tokens.update().where(regdb.tokens.c.id == made["id"])
                         .values(expires_at="2000-01-01T00:00:00.000000Z"))
    finally:
        database.dispose()
    tampered = alice.token[:-2] + ("AA" if not alice.token.endswith("AA") else "BB")
    for bad in (made["token"], tampered, "arfreg_" + "A" * 43, "eyJhbGciOiJub25lIn0.eyJzdWIiOiJhZG1pbiJ9.", "x" * 600):
        with server.client(bad) as c:
            r = c.get("/api/v1/whoami")
            assert r.status_code == 401 and error(r)["code"] == "UNAUTHORIZED", bad
            assert error(r)["message"] in ("the token is not valid", "a bearer token is required")


def test_d1_publish_without_credentials_is_401_audited_and_stores_nothing(server, alice, sample_package, tmp_path):
    name, data = alice.package(sample_package, tmp_path, "anon")
    before = helpers.state(server)
    with server.client(None) as c:
        r = upload(c, data, name, "1.0.0")
    assert r.status_code == 401 and error(r)["code"] == "UNAUTHORIZED"
    assert helpers.state(server) == before
    assert helpers.audit_lines(server, action="auth.failed", detail__route="/api/v1/uploads")
