"""The registry's HTML pages over HTTP against the real server (both engine pairs): addresses,
what the package page says, escaping of hostile metadata, security headers, that no API route
is shadowed, previews and their refusals, and the browser login with its CSRF checks."""

from __future__ import annotations

import hashlib
import html
import re

import httpx
import pytest

from registry.web.headers import CSP
from tests.registry.web.packages import HOSTILE_DESCRIPTION, HOSTILE_NAME

HTML = {"Accept": "text/html"}


def _get(server, path: str, **kw) -> httpx.Response:
    with server.client(None) as c:
        return c.get(path, headers=HTML, **kw)


def test_every_address_answers(server, published):
    owner, name = published.sample.split("/")
    for path in ("/", f"/search?q={name}", f"/{owner}", f"/{owner}/{name}", f"/{owner}/{name}/1.0.0",
                 f"/{owner}/{name}/-/request", "/-/login"):
        r = _get(server, path)
        assert r.status_code == 200, (path, r.text[:300])
        assert r.headers["content-type"].startswith("text/html")
    results = _get(server, f"/search?q={owner}").text
    assert f'href="/{published.sample}"' in results and f'href="/{published.hostile}"' in results
    assert f'href="/{published.sample}"' in _get(server, f"/{owner}").text


def test_unknown_package_is_a_404_page_for_browsers_and_oci_json_for_clients(server, published):
    owner = published.owner
    for path in (f"/{owner}/nothing-here", f"/{owner}/nothing-here/1.0.0", "/no-such-owner-x", f"/{owner}/BAD NAME",
                 f"/{published.sample}/9.9.9"):
        page = _get(server, path)
        assert page.status_code == 404 and "text/html" in page.headers["content-type"], path
        assert "no such page or avatar" in page.text
        with server.client(None) as c:
            api = c.get(path)
        assert api.status_code in (400, 404) and set(api.json()) == {"errors"}, path  # as the API answers


def test_api_routes_are_not_shadowed(server, published):
    owner, name = published.sample.split("/")
    with server.client(None) as c:
        assert c.get("/api/v1/registry").json()["apiVersion"] == 1
        assert c.get(f"/api/v1/packages/{owner}/{name}").json()["name"] == published.sample
        assert c.get("/api/v1/search", params={"q": name}).json()["results"]
        for path in ("/api/v1", "/api/v1/nothing", "/tuf/nothing", "/tuf/metadata/x/y", "/api/v1/packages/a"):
            r = c.get(path, headers=HTML)  # even a browser gets the API's JSON under its prefixes
            assert r.status_code == 404 and r.json()["errors"][0]["code"] == "NAME_UNKNOWN", path
        assert c.post("/api/v1/search").status_code == 405
        schema = c.get("/api/v1/openapi.json").json()
    assert all(p.startswith(("/api/", "/tuf/")) for p in schema["paths"]), sorted(schema["paths"])


def test_package_page_shows_signers_verification_licence_and_lods(server, published, publisher):
    page = _get(server, f"/{published.sample}").text
    assert "signature verified" in page
    assert publisher.key.public_key.keyid in page
    with server.client(None) as c:
        countersign = c.get("/api/v1/registry").json()["countersignKey"]["keyid"]
    assert countersign in page and "this registry (countersignature)" in page
    row = re.search(r'<tr class="signer publisher">(.*?)</tr>', page, re.S)
    assert row and "admin, an administrator (not the owner)" in row.group(1)  # the admin published for the owner
    for sentence in ("Anyone may use this avatar.", "Personal, non-profit use only: no commercial use.",
                     "You may not redistribute it.", "You may not modify it.", "Credit the author when you use it.",
                     "No age rating: suitable for every age."):
        assert sentence in page
    assert f"arf pull {published.sample}@1.0.0" in page
    assert f'href="/-/download/{published.sample}/1.0.0"' in page  # the session's download route
    assert "high_quality" in page and "low_quality" in page
    with server.client(None) as c:
        root = c.get("/tuf/metadata/1.root.json").content
    assert f"--root-sha256 {hashlib.sha256(root).hexdigest()}" in page


def test_hostile_metadata_renders_as_text(server, published):
    page = _get(server, f"/{published.hostile}").text
    assert "<script>window.__pwned" not in page and "<img src=x" not in page and "<b>bold</b>" not in page
    assert 'href="javascript:' not in page
    shown = re.search(r'<bdi id="avatar-name">(.*?)</bdi>', page, re.S)
    assert shown and html.unescape(shown.group(1)) == HOSTILE_NAME  # isolated: the RLO cannot reorder the page
    assert html.unescape(re.search(r'<p class="description" id="description"><bdi>(.*?)</bdi>', page, re.S)
                         .group(1)) == HOSTILE_DESCRIPTION
    for path in ("/", f"/search?q={published.owner}", f"/{published.owner}"):
        listing = _get(server, path).text
        assert "<script>window.__pwned" not in listing and "<b>bold</b>" not in listing, path
        assert "&lt;b&gt;bold&lt;/b&gt;" in listing, path


def test_security_headers_on_pages_files_and_api(server, published):
    with server.client(None) as c:
        responses = [c.get(f"/{published.sample}", headers=HTML), c.get("/-/static/app.css"),
                     c.get("/api/v1/registry"), c.get("/api/v1/nothing")]
    for r in responses:
        assert r.headers["content-security-policy"] == CSP
        assert r.headers["x-content-type-options"] == "nosniff"
        assert r.headers["x-frame-options"] == "DENY"
    assert "script-src 'self';" in CSP and "frame-ancestors 'none'" in CSP and "unsafe-inline" not in CSP
    page = responses[0].text
    assert re.search(r"<script(?![^>]*\bsrc=)[^>]*>", page) is None  # no inline script at all
    assert " on" not in re.sub(r'"[^"]*"', '""', " ".join(re.findall(r"<[a-z][^>]*>", page))).replace(" one", "")


def test_protected_lod_is_never_previewed(server, published):
    page = _get(server, f"/{published.protected}").text
    assert re.search(r'<tr class="lod protected">\s*<td><bdi>body</bdi></td><td><bdi>high_quality</bdi>', page)
    assert "/1.0.0/0.glb" not in page and "/1.0.0/0-front.png" not in page  # LOD 0 is the high one
    assert "/1.0.0/1.glb" in page or "/1.0.0/1-front.png" in page
    with server.client(None) as c:
        base = f"/-/preview/{published.protected}/1.0.0"
        for path in (f"{base}/0.glb", f"{base}/0-front.png", f"{base}/0-side.png"):
            r = c.get(path)
            assert r.status_code == 403 and r.json()["errors"][0]["code"] == "DENIED", path
        assert c.get(f"/{published.protected}", params={"lod": 0}, headers=HTML).text.count("/1.0.0/0.glb") == 0
        assert c.get(f"/-/preview/{published.protected}/1.0.0/1.glb").content[:4] == b"glTF"


def test_previews_are_glb_and_png_cached_by_digest(server, published):
    base = f"/-/preview/{published.sample}/1.0.0"
    with server.client(None) as c:
        glb = c.get(f"{base}/1.glb")
        assert glb.status_code == 200 and glb.headers["content-type"] == "model/gltf-binary"
        assert glb.content[:4] == b"glTF" and c.get(f"{base}/1.glb").content == glb.content
        png = c.get(f"{base}/1-front.png")
        assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
        assert c.get(f"{base}/7.glb").status_code == 404
        assert c.get(f"{base}/1-top.png").status_code == 404
        sha = c.get(f"/api/v1/packages/{published.sample}/1.0.0").json()["sha256"]
    assert (server.data_dir / "web-cache" / f"{sha}-1.glb").read_bytes() == glb.content


def test_three_is_served_from_the_tools_copy_with_bare_imports_rewritten(server):
    from registry.web import vendor

    if vendor.three_dir() is None:
        pytest.skip("three.js is not installed (make tools); the PNG fallback test covers this server")
    with server.client(None) as c:
        module = c.get("/-/three/build/three.module.js")
        assert module.status_code == 200 and module.headers["content-type"].startswith("text/javascript")
        loader = c.get("/-/three/examples/jsm/loaders/GLTFLoader.js").text
        assert "from '/-/three/build/three.module.js'" in loader and "from 'three'" not in loader
        for bad in ("../package.json", "build/../package.json", "package.json", "src/Three.js", ".x/y.js",
                    "build/three.cjs", "examples/jsm/%2e%2e/x.js"):
            assert c.get("/-/three/" + bad).status_code == 404, bad


def _csrf(text: str) -> str:
    return re.search(r'name="csrf" value="([0-9a-f]{64})"', text).group(1)


def test_login_sets_a_session_cookie_and_every_form_needs_its_csrf_token(server):
    with httpx.Client(base_url=server.url, headers=HTML) as c:
        form = c.get("/-/login")
        token = _csrf(form.text)
        assert c.cookies.get("arf_csrf")
        # no token, a wrong token, a foreign origin: refused, no session
        assert c.post("/-/login", data={"token": server.token}).status_code == 403
        assert c.post("/-/login", data={"token": server.token, "csrf": "0" * 64}).status_code == 403
        assert c.post("/-/login", data={"token": server.token, "csrf": token},
                      headers={"Origin": "http://evil.example"}).status_code == 403
        assert "arf_session" not in c.cookies
        bad = c.post("/-/login", data={"token": "arfreg_wrong", "csrf": token})
        assert bad.status_code == 401 and "arf_session" not in c.cookies
        ok = c.post("/-/login", data={"token": server.token, "csrf": token})
        assert ok.status_code == 303 and ok.headers["location"] == "/-/account"
        cookie = next(h for h in ok.headers.get_list("set-cookie") if h.startswith("arf_session="))
        attrs = {a.strip().split("=")[0].lower() for a in cookie.split(";")[1:]}
        assert {"httponly", "path", "max-age"} <= attrs and "samesite=lax" in cookie.lower()
        assert "secure" not in attrs  # plain http on loopback; over TLS it is set
        assert server.token not in cookie  # sealed, not the token itself
        account = c.get("/-/account")
        assert account.status_code == 200 and "Account: admin" in account.text
        # a tampered cookie is no session
        sealed = c.cookies.get("arf_session")
        tampered = sealed[:-2] + ("AA" if sealed[-2:] != "AA" else "BB")
        with httpx.Client(base_url=server.url, headers={**HTML, "Cookie": f"arf_session={tampered}"}) as other:
            assert other.get("/-/account").headers["location"] == "/-/login"
        # logging out needs the token too
        assert c.post("/-/logout", data={"x": "1"}).status_code == 403
        out = c.post("/-/logout", data={"csrf": _csrf(account.text)})
        assert out.status_code == 303 and "arf_session" not in c.cookies
        assert c.get("/-/account", follow_redirects=False).headers["location"] == "/-/login"


def test_a_key_registered_through_the_account_page_is_the_apis(server):
    from arfsec.security import PrivateKey

    key = PrivateKey.generate("ed25519")
    with httpx.Client(base_url=server.url, headers=HTML) as c:
        token = _csrf(c.get("/-/login").text)
        c.post("/-/login", data={"token": server.token, "csrf": token})
        page = c.get("/-/account").text
        pem = key.public_key.to_pem().decode()
        assert c.post("/-/account/keys", data={"name": "web", "pem": pem}).status_code == 403
        r = c.post("/-/account/keys", data={"name": "web", "pem": pem, "csrf": _csrf(page)})
        assert r.status_code == 200 and key.public_key.keyid in r.text
        bad = c.post("/-/account/keys", data={"name": "web2", "pem": "not a key", "csrf": _csrf(page)})
        assert bad.status_code == 400 and "not a public key" in bad.text
    with server.client(None) as c:
        assert c.get(f"/api/v1/keys/{key.public_key.keyid}").json()["user"] == "admin"


def test_yanked_versions_are_marked(server, publisher, sample_package, tmp_path):
    from tests.registry import helpers
    from tests.registry.web.packages import publish

    name = helpers.unique("yanky")
    publish(publisher, sample_package, tmp_path, name, "1.0.0")
    publish(publisher, sample_package, tmp_path, name, "1.1.0")
    with server.client() as c:
        assert c.post(f"/api/v1/packages/{name}/1.1.0/yank", json={"reason": "<i>broken</i> rig"}).status_code == 200
    latest = _get(server, f"/{name}").text
    assert 'id="shown-version">1.0.0<' in latest  # the newest version not yanked
    assert re.search(r'<li class="yanked">\s*<a href="/[^"]+/1.1.0">1.1.0</a>\s*<span class="yanked">yanked: '
                     r'<bdi>&lt;i&gt;broken&lt;/i&gt; rig</bdi>', latest)
    shown = _get(server, f"/{name}/1.1.0").text
    assert 'id="shown-version">1.1.0<' in shown and '<span class="yanked">yanked' in shown


def test_a_stored_package_that_no_longer_verifies_says_so(fresh, sample_package, tmp_path):
    from tests.registry import helpers
    from tests.registry.web.packages import publish

    srv = fresh().start()
    if srv.blobs is not None:
        pytest.skip("the bytes are changed in place on the files backend (S3 objects are covered by E8)")
    publisher = helpers.Publisher.register(srv)
    version = publish(publisher, sample_package, tmp_path, "admin/flipped")
    blob = srv.data_dir / "blobs" / "sha256" / version["sha256"][:2] / version["sha256"]
    data = bytearray(blob.read_bytes())
    data[len(data) // 3] ^= 0x01  # inside an entry: same size, so the server still serves it
    blob.chmod(0o644)
    blob.write_bytes(bytes(data))
    page = _get(srv, "/admin/flipped").text
    assert "signature not verified:" in page and "signature verified" not in page.replace("not verified", "")
    assert 'id="verification" class="failed"' in page


def test_without_three_the_page_shows_png_previews_and_says_why(fresh, sample_package, tmp_path):
    from tests.registry import helpers
    from tests.registry.web.packages import publish

    srv = fresh()
    srv.env["ARFSEC_THREE_DIR"] = str(tmp_path / "no-three-here")
    srv.start()
    publish(helpers.Publisher.register(srv), sample_package, tmp_path, "admin/flat")
    page = _get(srv, "/admin/flat").text
    assert "three.js is not installed on this server" in page and "viewer.js" not in page and 'id="viewer"' not in page
    pngs = re.findall(r'<img src="([^"]+\.png)"', page)
    assert len(pngs) == 2
    with srv.client(None) as c:
        for url in pngs:
            r = c.get(url)
            assert r.status_code == 200 and r.content[:4] == b"\x89PNG"
        assert c.get("/-/three/build/three.module.js").status_code == 404
