"""The pages follow the API's access rules (issue 16 item 5): a private avatar is a 404 page for
everyone without access, exactly like one that does not exist, on the package, version, owner,
search, home and preview addresses; its owner, logged in through the browser, sees it. A gated
avatar's page is readable by anyone (its metadata is public; its download is not)."""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from contextlib import contextmanager

import httpx

from tests.registry.people import Person

HTML = {"Accept": "text/html"}


def _csrf(text: str) -> str:
    found = re.search(r'name="csrf" value="([0-9a-f]{64})"', text)
    assert found, text[:300]
    return found.group(1)


@contextmanager
def _browser(server, token: str | None) -> Iterator[httpx.Client]:
    """A client holding a page session for `token` (None: anonymous)."""
    with httpx.Client(base_url=server.url, headers=HTML) as c:
        if token is not None:
            r = c.post("/-/login", data={"token": token, "csrf": _csrf(c.get("/-/login").text)})
            assert r.status_code == 303, r.text[:300]
        yield c


def _publish(alice: Person, sample_package, tmp_path, visibility: str) -> str:
    short = f"{visibility}{os.urandom(4).hex()}"
    name, data = alice.package(sample_package, tmp_path, short)
    r = alice.publish(data, name, visibility=visibility)
    assert r.status_code == 201, r.text
    return name


def test_a_private_avatar_is_a_404_page_for_bob_and_anonymous_and_a_page_for_its_owner(
        server, alice, bob, sample_package, tmp_path):
    name = _publish(alice, sample_package, tmp_path, "private")
    owner, short = name.split("/")
    absent = f"absent{os.urandom(4).hex()}"[:len(short)]
    missing = f"{owner}/{absent}"
    addresses = [f"/{name}", f"/{name}/1.0.0", f"/{name}/-/request", f"/-/preview/{name}/1.0.0/0.glb",
                 f"/-/preview/{name}/1.0.0/0-front.png"]
    for token in (None, bob.token):
        with _browser(server, token) as c:
            for path in addresses:
                r = c.get(path)
                twin = c.get(path.replace(name, missing))
                assert r.status_code == twin.status_code == 404, (path, r.status_code, twin.status_code)
                # the answer is the never-published twin's, but for the name that was asked
                assert r.text.replace(short, absent) == twin.text, path
            for listing in ("/", f"/{owner}", f"/search?q={short}"):
                r = c.get(listing)
                assert r.status_code == 200 and f'href="/{name}' not in r.text, listing
    with _browser(server, alice.token) as c:
        page = c.get(f"/{name}")
        assert page.status_code == 200, page.text[:300]
        assert "signature verified" in page.text and alice.key.public_key.keyid in page.text
        assert f'href="/{name}"' in c.get(f"/search?q={short}").text
        assert c.get(f"/-/preview/{name}/1.0.0/1.glb").status_code in (200, 403)  # 403: a protected LOD only


def test_a_gated_avatar_has_a_page_for_everyone(server, alice, bob, sample_package, tmp_path):
    name = _publish(alice, sample_package, tmp_path, "gated")
    for token in (None, bob.token):
        with _browser(server, token) as c:
            page = c.get(f"/{name}")
            assert page.status_code == 200, page.text[:300]
            assert "signature verified" in page.text
