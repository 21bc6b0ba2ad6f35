"""The registry's pages in a real headless Chromium (Debian's `chromium`, driven by Playwright
for Python with `executable_path`; never a downloaded browser), against a real `arf registry
serve` with the demo's sample avatar (`arf sample --seed 7 --with-animation`) published as
`admin/sample-avatar`.

Screenshots of the home, package and request pages (and `access.png`, bob's licence panel) are
written to `ARFSEC_SCREENSHOTS` (default `build/screenshots/`; `make screenshots` names the
folder), with `timings.json`: the
package page's first render (cold: the server's first look at the blob, verification
included; warm: the second visit) and the 3D preview's interactive time. They are measured and
reported, never asserted (no timed assertions in tests).

With CI=true a missing chromium or Playwright fails; elsewhere the tests skip and say why.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
import pytest

from arfsec.codec.png import decode_png
from tests.missing import missing
from tests.registry import helpers
from tests.registry.conftest import Server, make_server, new_engine
from tests.registry.web import packages

ROOT = Path(__file__).resolve().parents[3]
CHROMIUM = os.environ.get("ARFSEC_CHROMIUM", "/usr/bin/chromium")
# headless Chromium as root needs --no-sandbox; WebGL runs on SwiftShader (no GPU here): both
# `--use-angle=swiftshader --enable-unsafe-swiftshader` and `--use-gl=swiftshader` worked on
# Chromium 156; the ANGLE form is the one newer builds keep. Pages are composited in software,
# as Chrome does by itself on a machine without a usable GPU: SwiftShader compositing is what
# no user's browser does, and it cost every page ~70 ms of first paint here (docs/registry.md).
ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-dev-shm-usage",
        "--disable-gpu-compositing"]
SAMPLE = "admin/sample-avatar"
HOSTILE = "admin/hostile"


def _missing(reason: str) -> NoReturn:
    missing(reason, ci="the browser tests must run; .ci/run installs chromium")


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _missing("playwright is not installed (pip install -e '.[dev]')")
    if not Path(CHROMIUM).exists():
        _missing(f"{CHROMIUM} is missing (apt-get install -y chromium)")
    from registry.web import vendor

    if vendor.three_dir() is None:  # the 3D checks need the viewer; the PNG fallback has HTTP tests
        _missing("three.js is not installed (make tools installs it with npm)")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    from arfsec import SampleOptions, generate_sample

    tmp = tmp_path_factory.mktemp("browser-site")
    sample = tmp / "avatar.arf"
    generate_sample(sample, SampleOptions(seed=7, animation=True))
    small = tmp / "small.arf"
    generate_sample(small, SampleOptions(vertices=300, blendshapes=2, seed=5))
    with new_engine("sqlite-files") as engine:
        srv = make_server(engine, tmp / "data").start()
        try:
            publisher = helpers.Publisher.register(srv)
            packages.publish(publisher, packages.hostile(small, tmp / "hostile.arf"), tmp, HOSTILE)
            packages.publish(publisher, sample, tmp, SAMPLE)
            yield srv
        finally:
            srv.stop()


@pytest.fixture(scope="module")
def shots() -> Path:
    out = Path(os.environ.get("ARFSEC_SCREENSHOTS", ROOT / "build" / "screenshots"))
    out.mkdir(parents=True, exist_ok=True)
    return out


@pytest.fixture
def page(browser: Any) -> Iterator[Any]:
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    p = context.new_page()
    errors: list[str] = []
    p.on("pageerror", lambda e: errors.append(str(e)))
    p.on("console", lambda m: errors.append(m.text) if "Content Security Policy" in m.text else None)
    p.errors = errors
    try:
        yield p
    finally:
        context.close()


def _timings(shots: Path, **values: Any) -> None:
    path = shots / "timings.json"
    data = json.loads(path.read_text()) if path.exists() else {}
    data.update(values)
    path.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    print("timings:", values)


def _first_render(page: Any) -> dict[str, float]:
    """Navigation timing of the page just loaded, in ms from navigation start (waits for the paint entry)."""
    return page.evaluate("""() => new Promise((resolve) => {
        const report = (fcp) => {
            const nav = performance.getEntriesByType('navigation')[0];
            resolve({responseEnd: nav.responseEnd, domContentLoaded: nav.domContentLoadedEventEnd,
                     firstContentfulPaint: fcp ? fcp.startTime : null, htmlBytes: nav.transferSize});
        };
        new PerformanceObserver((list) => {
            const fcp = list.getEntriesByName('first-contentful-paint')[0];
            if (fcp) report(fcp);
        }).observe({type: 'paint', buffered: true});
        setTimeout(() => report(null), 5000);
    })""")


def _canvas(page: Any) -> np.ndarray:
    return decode_png(page.locator("#viewer-canvas").screenshot())[..., :3].astype(np.int16)


def _drawn_fraction(image: np.ndarray) -> float:
    """Pixels that differ clearly from the viewer's background (#f3f4f7)."""
    background = np.array([0xF3, 0xF4, 0xF7], dtype=np.int16)
    return float((np.abs(image - background).sum(axis=2) > 40).mean())


def test_search_finds_the_sample(site, page, shots):
    page.goto(site.url + "/")
    page.screenshot(path=str(shots / "home.png"), full_page=True)
    assert page.locator("#recent a", has_text="Sample Avatar").count() == 1
    page.fill("form.search.big input[name=q]", "sample")
    page.click("form.search.big button")
    page.wait_for_url("**/search?q=sample")
    link = page.locator(f'#results a[href="/{SAMPLE}"]')
    assert link.count() == 1
    link.click()
    page.wait_for_url(f"**/{SAMPLE}")
    # the server's first look at this blob: verification and the stored facts are not cached yet
    _timings(shots, packagePageColdMs=_first_render(page))
    assert page.locator("#shown-version").text_content() == "1.0.0"
    assert page.errors == []


def test_package_page_shows_the_verified_signer_and_the_licence(site, page, shots):
    with site.client(None) as c:
        version = c.get(f"/api/v1/packages/{SAMPLE}/1.0.0").json()
    publisher_key = next(s["keyid"] for s in version["signers"] if s["role"] == "publisher")
    page.goto(f"{site.url}/{SAMPLE}")
    verification = page.locator("#verification")
    assert "signature verified" in verification.text_content()
    assert "verified" in verification.get_attribute("class")
    signer = page.locator("tr.signer.publisher")
    assert signer.locator("code.keyid").text_content() == publisher_key
    assert "yes: admin, the owner" in signer.locator("td.registered").text_content()
    assert page.locator("tr.signer.registry code.keyid").count() == 1
    sentences = [s.strip() for s in page.locator(".licence-line .sentence").all_text_contents()]
    assert "Anyone may use this avatar." in sentences
    assert "Personal, non-profit use only: no commercial use." in sentences
    assert "You may not redistribute it." in sentences and "You may not modify it." in sentences
    assert page.locator(".licence-line.commercial.refused .icon").count() == 1
    assert page.locator("#pull-command").text_content() == f"arf pull {SAMPLE}@1.0.0"
    page.wait_for_selector("#viewer[data-state=ready]", timeout=60_000)
    page.screenshot(path=str(shots / "package.png"), full_page=True)
    page.goto(f"{site.url}/{SAMPLE}")
    warm = _first_render(page)
    _timings(shots, packagePageWarmMs=warm)
    assert page.errors == []


def test_the_3d_preview_draws_the_avatar_and_play_changes_the_frame(site, page, shots):
    page.goto(f"{site.url}/{SAMPLE}")
    page.wait_for_selector("#viewer[data-state=ready], #viewer[data-state=failed]", timeout=60_000)
    assert page.get_attribute("#viewer", "data-state") == "ready", page.locator("#viewer-status").text_content()
    ready_ms = float(page.get_attribute("#viewer", "data-ready-ms"))
    marks = page.evaluate("""() => Object.fromEntries(performance.getEntriesByType('mark')
        .filter((m) => m.name.startsWith('arf-')).map((m) => [m.name, Math.round(m.startTime)]))""")
    renderer = page.evaluate("""() => { const gl = document.createElement('canvas').getContext('webgl2');
        const ext = gl && gl.getExtension('WEBGL_debug_renderer_info');
        return ext ? gl.getParameter(ext.UNMASKED_RENDERER_WEBGL) : null; }""")
    rest = _canvas(page)
    drawn = _drawn_fraction(rest)
    assert drawn > 0.02, f"only {drawn:.2%} of the canvas differs from the background"
    # drag: the orbit controls turn the model
    box = page.locator("#viewer-canvas").bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] / 2 + 120, box["y"] + box["height"] / 2, steps=5)
    page.mouse.up()
    turned = _canvas(page)
    assert float((np.abs(turned - rest).sum(axis=2) > 40).mean()) > 0.005
    page.goto(f"{site.url}/{SAMPLE}")
    page.wait_for_selector("#viewer[data-state=ready]", timeout=60_000)
    rest = _canvas(page)
    wave = page.locator('button.play[data-sequence="wave"]')
    assert wave.is_enabled()
    wave.click()
    # The wave ends where it began (the arm back at rest), so frames are compared while it plays:
    # the arm is up from 0.67 s to 1.7 s of its 2 s. A busy machine makes frames and screenshots
    # slow, so every frame seen playing past 0.5 s is compared until one differs.
    changed, seen = 0.0, []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and changed <= 0.002:
        state, at = page.evaluate("""() => { const v = document.getElementById('viewer');
            return [v.dataset.state, Number(v.dataset.time || 0)]; }""")
        seen.append((state, at))
        if state == "done":
            break
        if at >= 0.5:
            changed = max(changed, float((np.abs(_canvas(page) - rest).sum(axis=2) > 40).mean()))
        else:
            page.wait_for_timeout(40)
    assert changed > 0.002, f"playing wave changed only {changed:.3%} of the pixels (last seen {seen[-5:]})"
    _timings(shots, previewInteractiveMs=ready_ms, previewMarksMs=marks, webglRenderer=renderer, drawnFraction=drawn,
             waveChangedFraction=changed)
    assert page.errors == []


def test_a_name_with_script_renders_as_text(site, page):
    dialogs: list[str] = []
    page.on("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))
    for path in (f"/{HOSTILE}", "/", "/admin"):
        page.goto(site.url + path)
        assert page.evaluate("() => window.__pwned") is None, path
    page.goto(f"{site.url}/{HOSTILE}")
    assert page.locator("#avatar-name").text_content() == packages.HOSTILE_NAME
    assert page.locator("#description").text_content() == packages.HOSTILE_DESCRIPTION
    assert page.locator("main img[src=x], main b, main a[href^=javascript]").count() == 0
    assert dialogs == [] and page.errors == []


def test_login_in_the_browser_and_the_request_page(site, page):
    page.goto(f"{site.url}/-/login")
    page.fill("#login input[name=token]", site.token)
    page.click("#login button")
    page.wait_for_url("**/-/account")
    assert page.locator("h1").text_content() == "Account: admin"
    cookie = next(c for c in page.context.cookies() if c["name"] == "arf_session")
    assert cookie["httpOnly"] and cookie["sameSite"] == "Lax" and not cookie["secure"]
    assert page.evaluate("() => document.cookie") == ""  # HttpOnly: no script reads either cookie
    page.goto(f"{site.url}/{SAMPLE}/-/request")
    assert "no request is needed" in page.locator("main").text_content()
    page.click("header form.inline button")
    page.wait_for_url(site.url + "/")
    assert page.locator("nav.who a", has_text="Log in").count() == 1
    assert page.errors == []


def _login(browser: Any, site: Server, token: str) -> tuple[Any, Any]:
    """A fresh browser context signed in through /-/login with `token`: (context, page)."""
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    p = context.new_page()
    p.errors = []
    p.on("pageerror", lambda e: p.errors.append(str(e)))
    p.goto(f"{site.url}/-/login")
    p.fill("#login input[name=token]", token)
    p.click("#login button")
    p.wait_for_url("**/-/account")
    return context, p


def test_bobs_request_alices_approval_and_bobs_download_work_by_clicking(site, browser, shots, tmp_path):
    from arfsec import SampleOptions, generate_sample
    from tests.registry.people import Person

    alice, bob = Person.create(site, "alice"), Person.create(site, "bob")
    sample = tmp_path / "small.arf"
    generate_sample(sample, SampleOptions(vertices=300, blendshapes=2, seed=11))
    name, data = alice.package(sample, tmp_path, "gated")
    published = alice.publish(data, name, visibility="gated")
    assert published.status_code == 201, published.text
    sha = published.json()["sha256"]
    bob_context, b = _login(browser, site, bob.token)
    alice_context, a = _login(browser, site, alice.token)
    try:
        # bob: the download is refused with the policy's rule; he asks, with a message
        b.goto(f"{site.url}/{name}")
        assert b.locator("#request-state .state").text_content() == "not sent"
        b.click("#download")
        b.wait_for_selector("#refusal-rule")
        assert b.locator("#refusal-rule code.rule-id").text_content() == "gated-avatar"
        b.goto(f"{site.url}/{name}")
        b.fill("#request-form textarea[name=message]", "<b>hi</b> may I use it in my stream?")
        b.click("#request-form button")
        b.wait_for_selector("#request-state .state.pending")
        assert b.locator("#licence-form").count() == 0
        # alice: the request page lists it; she approves by clicking
        a.goto(f"{site.url}/{name}")
        a.click("#review-requests")
        a.wait_for_url(f"**/{name}/-/request")
        row = a.locator(f'tr.request[data-user="{bob.name}"]')
        assert row.locator("td.message").text_content() == "<b>hi</b> may I use it in my stream?"
        assert row.locator("td.message b").count() == 0
        a.screenshot(path=str(shots / "request.png"), full_page=True)
        row.locator("form.approve button").click()
        a.wait_for_selector(f'tr.request.approved[data-user="{bob.name}"]')
        # bob: approved; he takes a licence and downloads by clicking
        b.goto(f"{site.url}/{name}")
        assert b.locator("#request-state .state").text_content() == "approved"
        b.fill("#licence-form input[name=days]", "3")
        b.click("#licence-form button")
        b.wait_for_selector("#my-licences li.licence.live")
        b.locator("#get").screenshot(path=str(shots / "access.png"))  # bob's side: the licence he holds
        with b.expect_download() as info:
            b.click("#download")
        path = info.value.path()
        assert hashlib.sha256(Path(path).read_bytes()).hexdigest() == sha
        # and revokes the licence on his account page: the next download is refused
        b.goto(f"{site.url}/-/account")
        b.locator("#licences tr.licence.live form.revoke-licence button").click()
        b.wait_for_selector("#licences tr.licence.ended")
        b.goto(f"{site.url}/{name}")
        b.click("#download")
        b.wait_for_selector("#refusal-rule")
        assert b.locator("#refusal-rule code.rule-id").text_content() == "gated-avatar"
        assert a.errors == [] and b.errors == []
    finally:
        bob_context.close()
        alice_context.close()


def test_screenshots_were_written(shots):
    for name in ("home.png", "package.png", "request.png"):
        data = (shots / name).read_bytes() if (shots / name).exists() else b""
        if not data:
            _missing(f"{name} was not written (an earlier browser test skipped or failed)")
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
