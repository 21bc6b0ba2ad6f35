"""The timestamp is short-lived and the refresh job re-signs it before it expires."""

from __future__ import annotations

import itertools
import json
import time

import pytest

from registry.service import Registry
from registry.settings import Settings
from registry.tufrepo import Expiry
from tests.registry import helpers


@pytest.mark.slow
def test_refresh_job_resigns_the_timestamp_when_half_its_life_is_gone(engine, tmp_path, monkeypatch):
    for k, v in engine.env.items():
        monkeypatch.setenv(k, v)
    data = tmp_path / "data"
    expiry = Expiry(timestamp=4)
    helpers.init_registry(data, engine.database, expiry=expiry)
    settings = Settings(data_dir=data, database_url=engine.database, blobs_url=engine.blobs, expiry=expiry,
                        refresh_interval=0.25)
    registry = Registry(settings)
    try:
        first = json.loads(registry.metadata_file("timestamp.json"))["signed"]
        assert registry.refresh_metadata() == {}  # more than half of its 4 s left: nothing to do
        registry.start_refresh_job()
        deadline = time.monotonic() + 20
        seen = [first]
        while time.monotonic() < deadline and seen[-1]["version"] < first["version"] + 2:
            ts = json.loads(registry.metadata_file("timestamp.json"))["signed"]
            if ts["version"] != seen[-1]["version"]:
                seen.append(ts)
            time.sleep(0.1)
        assert [s["version"] for s in seen] == list(range(first["version"], first["version"] + 3))
        assert all(a["expires"] < b["expires"] for a, b in itertools.pairwise(seen))
        snap = seen[-1]["meta"]["snapshot.json"]["version"]  # the snapshot it names is served
        assert json.loads(registry.metadata_file(f"{snap}.snapshot.json"))["signed"]["version"] == snap
    finally:
        registry.close()
