"""The signed index as a TUF client sees it (python-tuf's own `tuf.ngclient.Updater`)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from tuf.ngclient import Updater

from tests.registry.helpers import unique


def updater(server, tmp: Path, name: str = "client") -> Updater:
    meta = tmp / name / "metadata"
    targets = tmp / name / "targets"
    meta.mkdir(parents=True, exist_ok=True)
    targets.mkdir(parents=True, exist_ok=True)
    bootstrap = None if (meta / "root.json").exists() else server.root_path.read_bytes()
    return Updater(str(meta), server.url + "/tuf/metadata/", str(targets), server.url + "/tuf/targets/",
                   bootstrap=bootstrap)


def test_published_version_is_a_verified_target(server, publisher, sample_package, tmp_path):
    name = unique()
    data = publisher.package(sample_package, tmp_path, name)
    r = publisher.publish(data, name)
    assert r.status_code == 201, r.text
    v = r.json()
    up = updater(server, tmp_path)
    up.refresh()
    info = up.get_targetinfo(f"{name}/1.0.0.arf")
    assert info is not None
    assert info.length == v["size"] and info.hashes["sha256"] == v["sha256"]
    custom = info.custom["arfsec"]
    assert custom["name"] == name and custom["version"] == "1.0.0"
    assert custom["signers"] == [publisher.key.keyid]
    with server.client(None) as c:
        reg = c.get("/api/v1/registry").json()
    assert custom["registryKeyid"] == reg["countersignKey"]["keyid"]
    path = up.download_target(info)
    body = Path(path).read_bytes()
    assert hashlib.sha256(body).hexdigest() == v["sha256"]
    # the envelope entry's sha256 in the signed custom field is the stored package's envelope
    from arfsec import Package

    with Package.open(path) as pkg:
        env = pkg.read_entry(custom["envelope"]["name"])
        assert hashlib.sha256(env).hexdigest() == custom["envelope"]["sha256"]
        lods = custom["lods"]
        assert lods and all(set(lod["entries"]) <= set(pkg.reader.names()) for lod in lods.values())


def test_metadata_is_consistent_snapshot_and_timestamp_moves_on_publish(server, publisher, sample_package, tmp_path):
    with server.client(None) as c:
        ts1 = json.loads(c.get("/tuf/metadata/timestamp.json").content)
        name = unique()
        assert publisher.publish(publisher.package(sample_package, tmp_path, name), name).status_code == 201
        ts2 = json.loads(c.get("/tuf/metadata/timestamp.json").content)
        assert ts2["signed"]["version"] == ts1["signed"]["version"] + 1
        snap_v = ts2["signed"]["meta"]["snapshot.json"]["version"]
        snap = c.get(f"/tuf/metadata/{snap_v}.snapshot.json")
        assert snap.status_code == 200
        assert hashlib.sha256(snap.content).hexdigest() == ts2["signed"]["meta"]["snapshot.json"]["hashes"]["sha256"]
        old = c.get(f"/tuf/metadata/{snap_v - 1}.snapshot.json")
        assert old.status_code == 200  # readers of the previous snapshot are not broken
        targets = json.loads(c.get("/tuf/metadata/1.targets.json").content)
        succinct = targets["signed"]["delegations"]["succinct_roles"]
        assert succinct["name_prefix"] == "bins" and succinct["bit_length"] == 4
