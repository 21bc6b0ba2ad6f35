"""First end-to-end checks: init, serve, register a key, publish, read back, download."""

from __future__ import annotations

import hashlib

from tests.registry import helpers


def test_publish_then_download(server, publisher, sample_package, tmp_path):
    data = publisher.package(sample_package, tmp_path)
    r = publisher.publish(data)
    assert r.status_code == 201, r.text
    v = r.json()
    assert v["name"] == "alice/avatar" and v["uploadSha256"] == helpers.sha256(data)
    with server.client(None) as c:
        got = c.get("/api/v1/packages/alice/avatar/1.0.0/download", follow_redirects=True)
        assert got.status_code == 200
        assert hashlib.sha256(got.content).hexdigest() == v["sha256"]
