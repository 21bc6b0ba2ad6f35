"""The registry's package page and 3D preview in headless Chromium, against a baseline page of
the same server measured in the same run.

    .venv/bin/python benchmarks/bench_web_pages.py [--repeat 7]

The demo's sample avatar (`arf sample --seed 7 --with-animation`: 30k vertices, two LODs, stored
tracks) is published on `arf registry serve` (SQLite and files) on loopback; Debian's chromium
(`/usr/bin/chromium`, SwiftShader WebGL, software compositing as Chrome does without a GPU) is
driven by Playwright. Each repetition opens a fresh
browser context (nothing cached) and measures, in ms from navigation start:

- the package page's first contentful paint and its HTML's `responseEnd`, warm server (the
  blob's verification and facts cached) and, once, cold (the server's first look at the blob);
- the 3D preview's interactive time (the first frame of the model drawn, orbit controls and
  play buttons live), with the viewer's stages (three.js parsed, GLB loaded);
- the baseline: the login page's first contentful paint (1.5 KB of HTML, one stylesheet, no
  viewer): what this browser on this machine needs to paint any page of the site;
- the package page's first contentful paint when reached by a click on a search result (the
  search page first, same origin, same context): no new renderer process for its
  Cross-Origin-Opener-Policy, and the stylesheet revalidated rather than fetched;
- the package page's first contentful paint in a tab opened in the same instant as its window.

Every page but the last is opened in a browser that has settled: a fresh context opens a new
window, and for each new window Chrome loads its own address-bar UI (the "WebUI Top Renderer"
process, ~0.6 s of CPU on this two-core machine) beside the page. A user's browser did that
when its window opened, long before they navigated, so the tab waits `SETTLE_S` first; the last
row shows what that competition costs.

Targets (issue 16): package page first render under 300 ms on loopback, preview interactive
under 2 s. Medians are printed with the ratio of the package page to the baseline.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from _timing import machine_speed
from bench_registry_support import Registry, upload  # type: ignore[import-not-found]

ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-dev-shm-usage",
        "--disable-gpu-compositing"]
FCP = """() => new Promise((resolve) => {
    const report = (fcp) => resolve([performance.getEntriesByType('navigation')[0].responseEnd,
                                     fcp ? fcp.startTime : NaN]);
    new PerformanceObserver((l) => { const f = l.getEntriesByName('first-contentful-paint')[0]; if (f) report(f); })
        .observe({type: 'paint', buffered: true});
    setTimeout(() => report(null), 10000);
})"""
SETTLE_S = 1.5  # after a new window opens, time for Chrome's own UI to load (module docstring)
MARKS = """() => Object.fromEntries(performance.getEntriesByType('mark').filter((m) => m.name.startsWith('arf-'))
    .map((m) => [m.name, m.startTime]))"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    args = ap.parse_args()
    if not Path(args.chromium).exists():
        print(f"note: {args.chromium} is missing (apt-get install -y chromium); bench_web_pages skipped")
        return
    from playwright.sync_api import sync_playwright

    from arfsec import SampleOptions, generate_sample
    from arfsec.security import PrivateKey, sign_package

    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        sample = tmp / "avatar.arf"
        generate_sample(sample, SampleOptions(seed=7, animation=True))
        key = PrivateKey.generate("ed25519")
        sign_package(sample, key, name="admin/sample-avatar", version="1.0.0")
        reg = Registry(tmp).start()
        try:
            reg.register(key)
            with reg.client() as c:
                upload(c, sample, "admin/sample-avatar", "1.0.0")
            page_url = reg.url + "/admin/sample-avatar"
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=args.chromium, args=ARGS)
                try:
                    rows = []
                    def blank_tab(settle: bool) -> Any:
                        context = browser.new_context(viewport={"width": 1280, "height": 900})
                        page = context.new_page()
                        if settle:
                            time.sleep(SETTLE_S)
                        return context, page

                    for i in range(args.repeat + 1):
                        context, page = blank_tab(settle=True)
                        page.goto(reg.url + "/-/login")
                        _, base_fcp = page.evaluate(FCP)
                        context.close()
                        context, page = blank_tab(settle=True)
                        t = time.perf_counter()
                        page.goto(page_url)
                        response_end, fcp = page.evaluate(FCP)
                        page.wait_for_selector("#viewer[data-state=ready]", timeout=120_000)
                        ready = float(page.get_attribute("#viewer", "data-ready-ms"))
                        marks = page.evaluate(MARKS)
                        wall = (time.perf_counter() - t) * 1000
                        context.close()
                        # the way most visits arrive: a click on a search result, same origin
                        context, page = blank_tab(settle=True)
                        page.goto(reg.url + "/search?q=sample")
                        page.evaluate(FCP)
                        with page.expect_navigation():
                            page.click("a[href='/admin/sample-avatar']")
                        _, from_search = page.evaluate(FCP)
                        context.close()
                        context, page = blank_tab(settle=False)
                        page.goto(page_url)
                        _, unsettled = page.evaluate(FCP)
                        context.close()
                        rows.append((base_fcp, response_end, fcp, ready, from_search, unsettled, marks, wall))
                        label = "cold" if i == 0 else f"run {i}"
                        print(f"{label}: baseline FCP {base_fcp:.0f} ms; package page responseEnd {response_end:.0f} "
                              f"FCP {fcp:.0f} ({from_search:.0f} from the search page, {unsettled:.0f} as its "
                              f"window opens); preview three.js parsed "
                              f"{marks.get('arf-viewer-start', 0):.0f}, GLB "
                              f"{marks.get('arf-glb-loaded', 0):.0f}, interactive {ready:.0f} ms")
                finally:
                    browser.close()
        finally:
            reg.stop()
    warm = rows[1:]
    keys = ("base", "resp", "fcp", "ready", "search", "unsettled")
    med = {k: statistics.median(r[j] for r in warm) for j, k in enumerate(keys)}
    print(f"median of {len(warm)} (fresh browser context each, warm server): baseline FCP {med['base']:.0f} ms, "
          f"package page responseEnd {med['resp']:.0f} ms, FCP {med['fcp']:.0f} ms "
          f"({med['fcp'] / med['base']:.2f}x the baseline page; {med['search']:.0f} ms reached from the search page, "
          f"{med['unsettled']:.0f} ms in a tab opened as its window opens), "
          f"preview interactive {med['ready']:.0f} ms; "
          f"cold server: responseEnd {rows[0][1]:.0f} ms, FCP {rows[0][2]:.0f} ms")
    for ok, claim in ((med["fcp"] < 300, "package page first render < 300 ms (blank tab, median)"),
                      (med["search"] < 300, "package page first render < 300 ms (from a search result, median)"),
                      (med["ready"] < 2000, "preview interactive < 2000 ms (median)")):
        print(f"{'PASS' if ok else 'MISS'}  {claim}")
    print(machine_speed())


if __name__ == "__main__":
    main()
