"""The access flow in the browser (issue 16 item 4) over HTTP against the real server (both engine
pairs): bob asks for a gated avatar, alice approves or rejects on the request page, bob takes a
download licence and downloads through the session's route, revokes it; tokens and keys on the
account page. Each action is checked against what the API then answers (the same service call),
and each refusal for its status, the rule and reason on the page, and that nothing moved."""

from __future__ import annotations

import hashlib
import html
import os
import re
from collections.abc import Iterator
from contextlib import contextmanager

import httpx
import pytest

from tests.registry.people import Person

HTML = {"Accept": "text/html"}
MESSAGE = '<script>window.__pwned = 1</script> please \u202eevil'


class Browser:
    """An httpx client holding a page session, reading the CSRF token off each page it gets."""

    def __init__(self, client: httpx.Client) -> None:
        self.c = client
        self.csrf = ""

    def get(self, path: str) -> httpx.Response:
        r = self.c.get(path)
        found = re.search(r'name="csrf" value="([0-9a-f]{64})"', r.text)
        if found:
            self.csrf = found.group(1)
        return r

    def post(self, path: str, data: dict[str, str] | None = None, *, csrf: bool = True) -> httpx.Response:
        body = dict(data or {})
        if csrf:
            body["csrf"] = self.csrf
        return self.c.post(path, data=body or {"button": ""})  # a browser sends a form even when empty


@contextmanager
def browser(server, token: str | None) -> Iterator[Browser]:
    with httpx.Client(base_url=server.url, headers=HTML) as c:
        b = Browser(c)
        b.get("/-/login")
        if token is not None:
            r = b.post("/-/login", {"token": token})
            assert r.status_code == 303, r.text[:300]
        b.get("/")
        yield b


@pytest.fixture
def gated(server, alice, sample_package, tmp_path) -> str:
    name, data = alice.package(sample_package, tmp_path, f"gated{os.urandom(4).hex()}")
    r = alice.publish(data, name, visibility="gated")
    assert r.status_code == 201, r.text
    return name


def _requests(server, owner: Person, name: str) -> list[dict]:
    with owner.client() as c:
        r = c.get(f"/api/v1/access/{name}")
        assert r.status_code == 200, r.text
        return r.json()["requests"]


def _licences(person: Person) -> list[dict]:
    with person.client() as c:
        return c.get("/api/v1/licences").json()["licences"]


def _refused(r: httpx.Response, status: int, rule: str | None = None) -> str:
    """The refusal page: its status, and the rule and reason the service gave, as text."""
    assert r.status_code == status, (r.status_code, r.text[:400])
    assert r.headers["content-type"].startswith("text/html")
    if rule is not None:
        assert f'<code class="rule-id">{rule}</code>' in r.text, r.text[:2000]
        assert 'class="rule-reason"' in r.text
    found = re.search(r'<p class="problem" role="alert" id="refusal">(.*?)</p>', r.text, re.S)
    assert found, r.text[:800]
    return html.unescape(found.group(1))


def _tokens(person: Person) -> list[dict]:
    with person.client() as c:
        return c.get("/api/v1/tokens").json()["tokens"]


def _audit(server, name: str, event: str) -> list[dict]:
    with server.client() as c:
        lines = c.get("/api/v1/audit", params={"package": name}).json()["lines"]
    return [x for x in lines if x["action"] == event]


def test_bob_requests_alice_approves_bob_takes_a_licence_downloads_and_revokes(server, alice, bob, gated):
    version = f"/{gated}/1.0.0"
    with server.client(None) as c:
        sha = c.get(f"/api/v1/packages{version}").json()["sha256"]
    with browser(server, bob.token) as b:
        page = b.get(f"/{gated}").text
        assert 'id="request-form"' in page and 'id="licence-form"' not in page
        assert re.search(r'<span class="state none">not sent</span>', page)
        # before approval: no download, no licence; each refusal names the service's rule
        text = _refused(b.get(f"/-/download{version}"), 403, "gated-avatar")
        assert "download denied by rule 'gated-avatar'" in text
        text = _refused(b.post(f"/-/licence{version}", {"days": "3"}), 403, "gated-needs-approval")
        assert "the owner has not approved your access request" in text
        assert _licences(bob) == []
        denied = _audit(server, gated, "access.denied")
        assert sorted((x["actor"], x["detail"]["rule"]) for x in denied) == [
            (bob.name, "gated-avatar"), (bob.name, "gated-needs-approval")]  # both refusals are audited
        # without the form's CSRF token, or from another site: refused, and nothing is asked
        assert b.post(f"/{gated}/-/request", {"message": "x"}, csrf=False).status_code == 403
        foreign = b.c.post(f"/{gated}/-/request", data={"message": "x", "csrf": b.csrf},
                           headers={"Origin": "http://evil.example"})
        assert foreign.status_code == 403 and "another site" in foreign.text
        assert _requests(server, alice, gated) == []
        # the request, with an untrusted message
        r = b.post(f"/{gated}/-/request", {"message": MESSAGE})
        assert r.status_code == 303 and r.headers["location"] == f"/{gated}#access"
        page = b.get(f"/{gated}").text
        assert '<span class="state pending">pending</span>' in page and 'id="request-form"' not in page
        assert html.escape(MESSAGE, quote=False) in b.get(f"/{gated}/-/request").text
    assert [(x["user"], x["status"], x["message"]) for x in _requests(server, alice, gated)] == [
        (bob.name, "pending", MESSAGE)]

    with browser(server, alice.token) as a:
        page = a.get(f"/{gated}").text
        assert 'id="review-requests"' in page and "1 pending request(s)" in page
        page = a.get(f"/{gated}/-/request").text
        row = re.search(rf'<tr class="request pending" data-user="{bob.name}">(.*?)</tr>', page, re.S)
        assert row, page[:2000]
        assert "<script>window.__pwned" not in page and html.escape(MESSAGE, quote=False) in row.group(1)
        assert f'action="/{gated}/-/request/{bob.name}/approve"' in row.group(1)
        assert a.post(f"/{gated}/-/request/{bob.name}/approve", csrf=False).status_code == 403
        assert _requests(server, alice, gated)[0]["status"] == "pending"  # nothing moved
        r = a.post(f"/{gated}/-/request/{bob.name}/approve")
        assert r.status_code == 303 and r.headers["location"] == f"/{gated}/-/request"
        assert '<tr class="request approved"' in a.get(f"/{gated}/-/request").text
    assert _requests(server, alice, gated)[0]["status"] == "approved"
    assert [x["actor"] for x in _audit(server, gated, "access.approve")] == [alice.name]

    with browser(server, bob.token) as b:
        page = b.get(f"/{gated}").text
        assert '<span class="state approved">approved</span>' in page and 'id="licence-form"' in page
        # approved, no licence yet: still no download
        _refused(b.get(f"/-/download{version}"), 403, "gated-avatar")
        assert b.post(f"/-/licence{version}", {"days": "2"}, csrf=False).status_code == 403
        assert _licences(bob) == []
        r = b.post(f"/-/licence{version}", {"days": "2"})
        assert r.status_code == 303 and r.headers["location"] == f"{version}#access"
        [licence] = _licences(bob)
        assert licence["live"] and licence["version"] == "1.0.0" and licence["user"] == bob.name
        page = b.get(version).text
        assert f"Your licence <code>{licence['id']}</code>" in page and 'id="licence-form"' not in page
        got = b.c.get(f"/-/download{version}", follow_redirects=True)  # S3: a presigned redirect, as the API's
        assert got.status_code == 200, got.text[:300]
        assert hashlib.sha256(got.content).hexdigest() == sha
        if not got.history:
            assert got.headers["content-disposition"] == f'attachment; filename="{gated.split("/")[1]}-1.0.0.arf"'
        # the API never takes the session cookie: the same request there is anonymous, and refused
        api = b.c.get(f"/api/v1/packages{version}/download", headers={"Accept": "application/json"})
        assert api.status_code == 403 and api.json()["errors"][0]["detail"]["rule"] == "gated-avatar"
        # the licence on the account page, revoked from there
        account = b.get("/-/account").text
        assert re.search(rf'<tr class="licence live" data-licence="{licence["id"]}">', account)
        assert b.post(f"/-/licences/{licence['id']}/revoke", csrf=False).status_code == 403
        assert _licences(bob)[0]["live"]
        r = b.post(f"/-/licences/{licence['id']}/revoke")
        assert r.status_code == 303 and r.headers["location"] == "/-/account#licences"
        assert not _licences(bob)[0]["live"] and _licences(bob)[0]["revoked"]
        assert re.search(rf'<tr class="licence ended" data-licence="{licence["id"]}">', b.get("/-/account").text)
        _refused(b.get(f"/-/download{version}"), 403, "gated-avatar")
    assert [x["actor"] for x in _audit(server, gated, "licence.revoke")] == [bob.name]


def test_a_rejected_request_gets_no_licence_and_may_be_sent_again(server, alice, bob, gated):
    with browser(server, bob.token) as b:
        b.get(f"/{gated}")
        assert b.post(f"/{gated}/-/request", {"message": ""}).status_code == 303
    with browser(server, alice.token) as a:
        a.get(f"/{gated}/-/request")
        assert a.post(f"/{gated}/-/request/{bob.name}/reject").status_code == 303
    assert _requests(server, alice, gated)[0]["status"] == "rejected"
    with browser(server, bob.token) as b:
        page = b.get(f"/{gated}").text
        assert '<span class="state rejected">rejected</span>' in page and 'id="request-form"' in page
        _refused(b.post(f"/-/licence/{gated}/1.0.0", {"days": "1"}), 403, "gated-needs-approval")
        assert b.post(f"/{gated}/-/request", {"message": "again"}).status_code == 303
    assert _requests(server, alice, gated)[0]["status"] == "pending"


def test_only_a_manager_approves_and_only_a_signed_in_viewer_acts(server, alice, bob, gated):
    carol = Person.create(server, "carol")
    with browser(server, bob.token) as b:
        b.get(f"/{gated}")
        b.post(f"/{gated}/-/request", {"message": "hi"})
    with browser(server, carol.token) as c:
        page = c.get(f"/{gated}/-/request").text
        assert f"/-/request/{bob.name}/approve" not in page and bob.name not in page  # others' requests: not shown
        text = _refused(c.post(f"/{gated}/-/request/{bob.name}/approve"), 403)
        assert text == f"only the owner or a maintainer of {gated} may change its access"
        # bob approving his own request: the same refusal
    with browser(server, bob.token) as b:
        b.get(f"/{gated}")
        _refused(b.post(f"/{gated}/-/request/{bob.name}/approve"), 403)
    assert _requests(server, alice, gated)[0]["status"] == "pending"
    with browser(server, None) as anon:
        anon.get(f"/{gated}")
        text = _refused(anon.post(f"/{gated}/-/request/{bob.name}/approve"), 401)
        assert text.startswith("log in first")
        _refused(anon.post(f"/{gated}/-/request", {"message": "x"}), 401)
        _refused(anon.post(f"/-/licence/{gated}/1.0.0", {"days": "1"}), 401)
        _refused(anon.get(f"/-/download/{gated}/1.0.0"), 403, "gated-avatar")
        assert 'id="access-login"' in anon.get(f"/{gated}").text
    assert [x["status"] for x in _requests(server, alice, gated)] == ["pending"]


def test_request_and_licence_form_refusals_are_the_services(server, alice, bob, gated, sample_package, tmp_path):
    name, data = alice.package(sample_package, tmp_path, f"open{os.urandom(4).hex()}")
    assert alice.publish(data, name).status_code == 201
    with browser(server, bob.token) as b:
        b.get(f"/{name}")
        text = _refused(b.post(f"/{name}/-/request", {"message": "x"}), 400)
        assert "access requests are for gated packages" in text
        text = _refused(b.post(f"/{gated}/-/request", {"message": "x" * 1001}), 400)
        assert "at most 1000 characters" in text
        text = _refused(b.post(f"/{gated}/-/request", {"message": "a\x00b"}), 400)
        assert "no control characters" in text
        assert _requests(server, alice, gated) == []
    with browser(server, alice.token) as a:
        a.get(f"/{gated}")
        for days, said in (("0", "a licence lasts 1 to 365 days"), ("366", "a licence lasts 1 to 365 days"),
                           ("soon", "days is a whole number")):
            assert said in _refused(a.post(f"/-/licence/{gated}/1.0.0", {"days": days}), 400)
        assert _licences(alice) == []
        # the owner needs no approval: a licence from the package page
        assert a.post(f"/-/licence/{gated}/1.0.0", {"days": "1"}).status_code == 303
        assert len(_licences(alice)) == 1
        _refused(a.post(f"/-/licence/{gated}/9.9.9", {"days": "1"}), 404)
        assert len(_licences(alice)) == 1


def test_a_public_avatar_downloads_through_the_session_route_for_anyone(server, published):
    with server.client(None) as c:
        api = c.get(f"/api/v1/packages/{published.sample}/1.0.0/download", follow_redirects=True)
    assert api.status_code == 200
    with browser(server, None) as anon:
        page = anon.get(f"/{published.sample}").text
        assert 'id="request-form"' not in page and 'id="licence-form"' not in page
        r = anon.c.get(f"/-/download/{published.sample}/1.0.0", follow_redirects=True)
        assert r.status_code == 200 and r.content == api.content
        ranged = anon.c.get(f"/-/download/{published.sample}/1.0.0", headers={"Range": "bytes=0-9"},
                            follow_redirects=True)
        assert ranged.status_code == 206 and ranged.content == api.content[:10]
        assert "no request is needed" in anon.get(f"/{published.sample}/-/request").text
    with browser(server, None) as anon:
        r = anon.c.get(f"/-/download/{published.sample}/9.9.9")
        assert r.status_code == 404 and "no such page or avatar" in r.text


def test_a_protected_version_needs_a_licence_even_when_public(server, published):
    bob = Person.create(server, "bob")
    with browser(server, bob.token) as b:
        page = b.get(f"/{published.protected}").text
        assert 'id="licence-form"' in page and 'id="request-form"' not in page
        _refused(b.get(f"/-/download/{published.protected}/1.0.0"), 403, "protected-needs-licence")
        assert b.post(f"/-/licence/{published.protected}/1.0.0", {"days": "1"}).status_code == 303
        assert b.c.get(f"/-/download/{published.protected}/1.0.0", follow_redirects=True).status_code == 200


def test_tokens_are_listed_created_once_and_revoked_on_the_account_page(server, bob):
    with browser(server, bob.token) as b:
        page = b.get("/-/account").text
        assert re.search(r'<tr class="token active" data-token="\d+">', page) and "(this session)" in page
        before = len(_tokens(bob))
        assert b.post("/-/account/tokens", {"scopes": "read", "days": "7"}, csrf=False).status_code == 403
        r = b.post("/-/account/tokens", {"name": "laptop", "scopes": "read", "days": "7"})
        assert r.status_code == 201, r.text[:500]
        token = re.search(r'<code id="new-token-value">(arfreg_[^<]+)</code>', r.text).group(1)
        with server.client(token) as c:
            assert c.get("/api/v1/whoami").json()["user"] == bob.name
        listed = _tokens(bob)
        assert len(listed) == before + 1
        new = next(t for t in listed if t["name"] == "laptop")
        assert new["scopes"] == ["read"]
        assert token not in b.get("/-/account").text  # shown once
        # the service's refusals: a scope bob's token does not hold, bad days, an unknown scope
        for fields, status, said in (({"scopes": "admin"}, 403, "your token cannot grant the scope 'admin'"),
                                     ({"scopes": "read", "days": "400"}, 400, "a token lives 1 to 366 days"),
                                     ({"scopes": "write"}, 400, "unknown scope 'write'"),
                                     ({"scopes": "publish:someone-else/*"}, 403, "cannot grant the scope")):
            r = b.post("/-/account/tokens", fields)
            assert r.status_code == status and said in html.unescape(r.text), (fields, r.text[:300])
        assert len(_tokens(bob)) == before + 1
        # revoke: without the CSRF token nothing happens; someone else's token is "no such token"
        assert b.post(f"/-/account/tokens/{new['id']}/revoke", csrf=False).status_code == 403
        with server.client(token) as c:
            assert c.get("/api/v1/whoami").status_code == 200
        with server.client() as c:
            admin_id = c.get("/api/v1/tokens").json()["tokens"][0]["id"]
        r = b.post(f"/-/account/tokens/{admin_id}/revoke")
        assert r.status_code == 404 and "no such token" in r.text
        r = b.post(f"/-/account/tokens/{new['id']}/revoke")
        assert r.status_code == 303
        with server.client(token) as c:
            assert c.get("/api/v1/whoami").status_code == 401
        assert re.search(rf'<tr class="token revoked" data-token="{new["id"]}">', b.get("/-/account").text)
        # revoking the session's own token ends the session at once
        current = next(t for t in listed if t["current"])  # listed with bob.token, the session's
        r = b.post(f"/-/account/tokens/{current['id']}/revoke")
        assert r.status_code == 303
        assert b.c.get("/-/account").headers["location"] == "/-/login"


def test_a_key_is_revoked_on_the_account_page(server, bob):
    keyid = bob.key.public_key.keyid
    with browser(server, bob.token) as b:
        page = b.get("/-/account").text
        assert f'action="/-/account/keys/{keyid}/revoke"' in page
        assert b.post(f"/-/account/keys/{keyid}/revoke", csrf=False).status_code == 403
        with server.client(None) as c:
            assert c.get(f"/api/v1/keys/{keyid}").json()["revoked"] is False
        assert b.post(f"/-/account/keys/{keyid}/revoke").status_code == 303
        with server.client(None) as c:
            assert c.get(f"/api/v1/keys/{keyid}").json()["revoked"] is True
        assert b.post("/-/account/keys/nosuchkey/revoke").status_code == 404
