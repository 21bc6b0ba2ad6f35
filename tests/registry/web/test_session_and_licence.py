"""Units of the pages: the session seal and CSRF tokens, and the licence sentences."""

from __future__ import annotations

import time

import pytest
from starlette.requests import Request
from starlette.responses import Response

from arfsec.model import License, Metadata
from registry.web.licence import licence_lines
from registry.web.session import SESSION_SECONDS, Sessions


def _request(scheme: str = "http", cookies: str = "", origin: str | None = None) -> Request:
    headers = [(b"host", b"reg.example")]
    if cookies:
        headers.append((b"cookie", cookies.encode()))
    if origin:
        headers.append((b"origin", origin.encode()))
    return Request({"type": "http", "method": "POST", "scheme": scheme, "path": "/", "headers": headers,
                    "server": ("reg.example", 443 if scheme == "https" else 80), "query_string": b""})


def test_a_session_opens_only_unaltered_unexpired_and_with_its_key(tmp_path, monkeypatch):
    sessions = Sessions(tmp_path / "keys" / "web-session.key")
    assert (tmp_path / "keys" / "web-session.key").stat().st_mode & 0o777 == 0o600
    sealed = sessions.seal("arfreg_secret")
    assert "arfreg_secret" not in sealed
    assert sessions.open(sealed).token == "arfreg_secret"
    assert Sessions(tmp_path / "keys" / "web-session.key").open(sealed).token == "arfreg_secret"  # same key file
    assert Sessions(tmp_path / "other.key").open(sealed) is None
    flipped = sealed[:20] + ("A" if sealed[20] != "A" else "B") + sealed[21:]
    for bad in (flipped, sealed[:-4], "", "!!!", "A" * 5000, None):
        assert sessions.open(bad) is None
    later = time.time() + SESSION_SECONDS + 5
    monkeypatch.setattr(time, "time", lambda: later)
    assert sessions.open(sealed) is None


def test_cookies_are_secure_over_tls_and_csrf_is_checked(tmp_path):
    sessions = Sessions(tmp_path / "k.key")
    for scheme, secure in (("https", True), ("http", False)):
        response = Response()
        sessions.set_cookie(response, _request(scheme), "arf_session", "v", max_age=60)
        header = response.headers["set-cookie"].lower()
        assert "httponly" in header and "samesite=lax" in header and ("secure" in header) == secure
    seed = "s" * 32
    token = sessions.csrf_token(seed)
    sessions.check_csrf(_request(cookies=f"arf_csrf={seed}", origin="https://reg.example"), token)
    from registry.errors import RegistryError

    cookie = f"arf_csrf={seed}"
    for request, form in ((_request(cookies=cookie), None), (_request(cookies=cookie), "0" * 64), (_request(), token),
                          (_request(cookies=cookie, origin="https://evil.example"), token)):
        with pytest.raises(RegistryError) as e:
            sessions.check_csrf(request, form)
        assert e.value.oci_code == "DENIED"


def _meta(**lic) -> Metadata:
    return Metadata(name="a", id="x", age=30, gender="f", license=License(**lic) if lic else None)


def test_licence_sentences_follow_the_vrm_vocabulary_and_the_restrictive_defaults():
    lines = {x.topic: x for x in licence_lines(_meta())}
    assert lines["who"].sentence == "Only the author may use this avatar." and not lines["who"].stated
    assert lines["commercial"].allowed is False and lines["redistribution"].allowed is False
    assert lines["modification"].sentence == "You may not modify it."
    assert lines["credit"].sentence == "Credit the author when you use it."
    open_ = {x.topic: x for x in licence_lines(_meta(
        avatarPermission="everyone", commercialUsage="corporation", allowRedistribution=True,
        modification="allowModificationRedistribution", creditNotation="unnecessary",
        allowExcessivelyViolentUsage=True))}
    assert open_["who"].allowed and open_["who"].stated
    assert open_["commercial"].sentence == "Commercial use is allowed, by companies too."
    assert open_["redistribution"].sentence == "You may redistribute it."
    assert open_["modification"].sentence == "You may modify it and redistribute the result."
    assert open_["credit"].sentence == "No credit is needed."
    assert open_["violent"].sentence == "Excessively violent use is allowed." and open_["sexual"].allowed is False
    rated = Metadata.model_validate({"name": "a", "id": "x", "age": 30, "gender": "f", "contentRating": "R18"})
    age = {x.topic: x for x in licence_lines(rated)}["age"]
    assert age.sentence.startswith("Rated 18+") and age.icon == "18+"
    unreadable = Metadata.model_validate({"name": "a", "id": "x", "age": 30, "gender": "f", "contentRating": "weird"})
    assert {x.topic: x for x in licence_lines(unreadable)}["age"].sentence.startswith("Rated 18+")
    minor = {x.topic: x for x in licence_lines(Metadata(name="a", id="x", age=-1, gender="f"))}["age"]
    assert "may depict a minor" in minor.sentence
