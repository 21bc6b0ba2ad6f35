"""Key release (registry.keyrelease; SECURITY.md 10 B13 partial entitlement, B16 licence
responses) against the real server on both engine pairs: keys only against a live licence,
only to a registered X25519 key, only for kids deposited with the registry, never in clear,
each release audited."""

from __future__ import annotations

import base64

import pytest

from arfsec.security import PrivateKey, load_public_key, unwrap_key
from arfsec.security.package_protect import protect_package
from tests.registry import helpers
from tests.registry.people import Person, error


@pytest.fixture
def protected(server, alice, sample_package, tmp_path):
    """alice's public package whose high LOD is protected, its keys deposited with the registry."""
    with server.client(None) as c:
        info = c.get("/api/v1/registry").json()["keyRelease"]
    release = load_public_key(info["publicKeyPem"].encode())
    result = protect_package(sample_package, tmp_path / "protected.arf", "lod:high_quality", recipients=[release],
                             key_uri=server.url + info["endpoint"])
    keys = {k.kid: k.secret() for k in result.keys}
    result.keys.wipe()
    name = f"{alice.name}/locked"
    data = helpers.signed_copy(tmp_path / "protected.arf", tmp_path / "signed.arf", alice.key, name,
                               "1.0.0").read_bytes()
    r = alice.publish(data, name)
    assert r.status_code == 201, r.text
    assert r.json()["protected"]
    return name, r.json(), keys


def _x25519(person: Person) -> PrivateKey:
    key = PrivateKey.generate("x25519")
    with person.client() as c:
        r = c.post("/api/v1/keys", json={"name": "device", "publicKeyPem": key.public_key.to_pem().decode()})
        assert r.status_code == 201, r.text
    return key


def _release(person: Person, name: str, kids: list[str], recipient: str):
    with person.client() as c:
        return c.post("/api/v1/key-release", json={"name": name, "version": "1.0.0", "kids": kids,
                                                   "recipient": recipient})


def test_keys_are_released_only_against_a_live_licence(server, bob, protected):
    name, v, keys = protected
    device = _x25519(bob)
    kids = sorted(keys)
    before = helpers.state(server)
    r = _release(bob, name, kids, device.keyid)
    assert r.status_code == 403 and error(r)["code"] == "DENIED" and error(r)["detail"]["action"] == "get-key"
    with bob.client() as c:  # and a protected version is not downloaded without a licence either
        d = c.get(f"/api/v1/packages/{name}/1.0.0/download", follow_redirects=True)
        assert d.status_code == 403 and error(d)["detail"]["rule"] == "protected-needs-licence"
    assert helpers.state(server) == before
    assert helpers.audit_lines(server, action="access.denied", actor=bob.name, package=name, detail__request="get-key")
    with bob.client() as c:
        lic = c.post(f"/api/v1/packages/{name}/1.0.0/licences", json={"days": 1}).json()
    r = _release(bob, name, kids, device.keyid)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["licence"] == lic["id"] and body["expiresAt"] == lic["expiresAt"] and body["refused"] == []
    for item in body["keys"]:
        secret = keys[item["kid"]]
        assert base64.urlsafe_b64encode(secret).rstrip(b"=").decode() not in r.text and secret.hex() not in r.text
        got = unwrap_key(item["wrapped"], device, body["avatarId"], item["kid"])
        assert got.secret() == secret
        got.wipe()
    for kid in kids:
        lines = helpers.audit_lines(server, action="key.release", actor=bob.name, detail__kid=kid)
        assert len(lines) == 1 and lines[0]["detail"]["licence"] == lic["id"] and lines[0]["digest"] == \
            f"sha256:{v['sha256']}"
    with bob.client() as c:  # B16: a revoked licence stops the next release at once
        c.post(f"/api/v1/licences/{lic['id']}/revoke")
    r = _release(bob, name, kids, device.keyid)
    assert r.status_code == 403 and error(r)["code"] == "DENIED"


def test_b13_only_the_kids_deposited_are_released(server, bob, protected):
    name, _v, keys = protected
    device = _x25519(bob)
    with bob.client() as c:
        c.post(f"/api/v1/packages/{name}/1.0.0/licences", json={"days": 1})
    kid = sorted(keys)[0]
    r = _release(bob, name, [kid, "0" * 32], device.keyid)
    assert r.status_code == 200
    body = r.json()
    assert [k["kid"] for k in body["keys"]] == [kid]
    assert body["refused"] == [{"kid": "0" * 32, "rule": "unknown-kid", "reason": "no protection configuration has "
                                "this key id"}]


def test_keys_go_only_to_a_registered_x25519_key_of_the_account(server, alice, bob, protected):
    name, _v, keys = protected
    with bob.client() as c:
        c.post(f"/api/v1/packages/{name}/1.0.0/licences", json={"days": 1})
    stranger = PrivateKey.generate("x25519")  # never registered
    alices = _x25519(alice)  # registered, but to another account
    before = helpers.state(server)
    for recipient in (stranger.keyid, alices.keyid, bob.key.keyid):  # bob's ed25519 signing key: not a recipient
        r = _release(bob, name, sorted(keys), recipient)
        assert r.status_code == 403 and error(r)["code"] == "DENIED", recipient
        assert "registered to your account" in error(r)["message"]
    assert helpers.state(server) == before
    assert helpers.audit_lines(server, action="access.denied", actor=bob.name, detail__rule="recipient-not-registered")
