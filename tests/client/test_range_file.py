"""HttpRangeFile against a real HTTP server on 127.0.0.1 that honours (or breaks) Range."""

from __future__ import annotations

import re
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from arfsec.avatar import Avatar
from arfsec.client import HttpRangeFile
from arfsec.errors import TransportError, UsageError
from arfsec.package import Package


class _Site:
    def __init__(self) -> None:
        self.data = b""
        self.etag = '"v1"'
        self.mode = "ok"  # "ok", "ignore-range", "wrong-range"


def _handler(site: _Site) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args: object) -> None:
            pass

        def do_GET(self) -> None:
            m = re.fullmatch(r"bytes=(\d+)-(\d+)", self.headers.get("Range", ""))
            if site.mode == "ignore-range" or m is None or self.headers.get("If-Range", site.etag) != site.etag:
                self.send_response(200)
                self.send_header("Content-Length", str(len(site.data)))
                self.send_header("ETag", site.etag)
                self.end_headers()
                self.wfile.write(site.data)
                return
            a, b = int(m.group(1)), min(int(m.group(2)), len(site.data) - 1)
            if site.mode == "wrong-range":
                a += 1
            body = site.data[a : b + 1]
            self.send_response(206)
            self.send_header("Content-Range", f"bytes {a}-{b}/{len(site.data)}")
            self.send_header("Content-Length", str(len(body)))
            self.send_header("ETag", site.etag)
            self.end_headers()
            self.wfile.write(body)

    return Handler


@pytest.fixture
def site(small_sample) -> Iterator[tuple[_Site, str]]:
    s = _Site()
    s.data = small_sample.read_bytes()
    server = ThreadingHTTPServer(("127.0.0.1", 0), _handler(s))
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True)
    thread.start()
    try:
        yield s, f"http://127.0.0.1:{server.server_address[1]}/avatar.arf"
    finally:
        server.shutdown()
        server.server_close()


def test_one_lod_over_http_fetches_only_what_it_needs(site):
    s, url = site
    with HttpRangeFile(url) as f, Package.open(f) as pkg:
        assert f.size == len(s.data)
        before = f.bytes_fetched
        avatar = Avatar.load(pkg, lod="low_quality")
        lod_bytes = sum(pkg.reader.info(u).size for u in avatar.entries_read)
        assert f.bytes_fetched - before < 1.2 * lod_bytes + 4096
        assert f.bytes_fetched < len(s.data) / 5
        assert avatar.meshes[0].vertex_count > 0


def test_a_server_ignoring_range_is_refused(site):
    s, url = site
    s.mode = "ignore-range"
    with pytest.raises(TransportError, match="ignored the Range request"):
        HttpRangeFile(url)


def test_a_wrong_content_range_is_refused(site):
    s, url = site
    s.mode = "wrong-range"
    with pytest.raises(TransportError, match="does not answer"):
        HttpRangeFile(url)


def test_a_package_replaced_mid_read_is_refused(site):
    s, url = site
    with HttpRangeFile(url) as f:
        s.etag = '"v2"'  # the server now holds another version: If-Range no longer matches
        f.seek(0)
        with pytest.raises(TransportError, match="changed since it was opened"):
            f.read(100)


def test_only_http_urls():
    with pytest.raises(UsageError):
        HttpRangeFile("file:///etc/passwd")


def test_cli_inspect_and_cat_read_a_url(site):
    import json

    from click.testing import CliRunner

    from arfsec.cli import app

    s, url = site
    runner = CliRunner()
    res = runner.invoke(app, ["inspect", "--json", url])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["assets"][0]["lods"][1]["name"] == "low_quality"
    res = runner.invoke(app, ["cat", url, "data/skeleton_ibm.bin"])
    with Package.open(__import__("io").BytesIO(s.data)) as pkg:
        assert res.stdout_bytes == pkg.read_entry("data/skeleton_ibm.bin")


# --- issue 10: bounded bodies, no decompression, the validator on every response ---------------


@pytest.fixture
def hostile(small_sample):  # type: ignore[no-untyped-def]
    from tests.security.hostile import Site, serve

    s = Site(good=small_sample.read_bytes(), evil=small_sample.read_bytes())
    with serve(s) as url:
        yield s, url


def test_a_compressed_range_response_is_refused(hostile):  # type: ignore[no-untyped-def]
    s, url = hostile
    s.gzip = True
    with pytest.raises(TransportError, match="Content-Encoding 'gzip'"):
        HttpRangeFile(url)


def test_a_body_past_its_content_range_is_refused_at_the_first_extra_byte(hostile):  # type: ignore[no-untyped-def]
    from arfsec.errors import ResponseTooLarge

    s, url = hostile
    with HttpRangeFile(url) as f:
        s.extra_body = 50 << 20  # 50 MiB more than promised: never buffered
        f.seek(0)
        with pytest.raises(ResponseTooLarge) as e:
            f.read(100)
        assert e.value.limit == 100
        assert f.bytes_fetched == 1  # only the probe's byte was ever accepted


def test_a_changed_entity_tag_is_refused_even_when_if_range_is_ignored(hostile):  # type: ignore[no-untyped-def]
    s, url = hostile
    with HttpRangeFile(url) as f:
        s.etag_after[len(s.requests) + 2] = '"sha256:other"'  # the second read after the probe
        f.seek(0)
        assert len(f.read(64)) == 64
        f.seek(1000)
        with pytest.raises(TransportError, match="changed since it was opened"):
            f.read(64)


def test_cli_cat_with_trust_over_http_checks_the_entry(tmp_path):  # type: ignore[no-untyped-def]
    from click.testing import CliRunner

    from arfsec.cli import app
    from arfsec.sample.build import SampleOptions, generate_sample
    from tests.security.helpers import ALICE, signed_copy
    from tests.security.hostile import Site, entry_span, evil_twin, serve

    signed = tmp_path / "s.arf"
    generate_sample(tmp_path / "u.arf", SampleOptions(vertices=1200, seed=2))
    signed_copy(tmp_path / "u.arf", signed)
    pem = tmp_path / "alice.pem"
    pem.write_bytes(ALICE.public_key.to_pem())
    entry = "data/skeleton_ibm.bin"
    site = Site(good=signed.read_bytes(), evil=evil_twin(signed, tmp_path / "e.arf", entry).read_bytes(),
                span=entry_span(signed, entry), switch_after=0)  # the entry is forged from the first read
    runner = CliRunner()
    with serve(site) as url:
        res = runner.invoke(app, ["cat", url, entry])
        assert res.exit_code == 0 and res.stdout_bytes != _entry(signed, entry)  # CRC-32 is fooled
        site.touched = 0
        res = runner.invoke(app, ["cat", url, entry, "--trust-file", str(pem)])
        assert res.exit_code == 4 and res.stdout_bytes == b""
        site.evil = site.good
        res = runner.invoke(app, ["cat", url, entry, "--trust-file", str(pem)])
        assert res.exit_code == 0 and res.stdout_bytes == _entry(signed, entry)


def _entry(path, name):  # type: ignore[no-untyped-def]
    from arfsec.container import ZipReader

    with ZipReader(path) as r:
        return r.read(name)
