"""Issue 10: budgets per operation, each attack built here and refused (or survived) cheaply."""

from __future__ import annotations

import hashlib
import json
import random
import shutil
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from arfsec.avatar import Avatar
from arfsec.codec.tensor import encode_tensor
from arfsec.container import ZipReader, write_package
from arfsec.errors import LimitExceeded
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.package import Package
from arfsec.stream import ConfigUnit, decode_track, encode_unit
from arfsec.validate import validate_package
from tests.bounds import refused_cheaply, runs_cheaply
from tests.codec.test_gltf_budget import zero_filled_bomb
from tests.conftest import CountingFile


def entries_of(path: Path) -> dict[str, bytes]:
    with ZipReader(path) as r:
        return {n: r.read(n) for n in r.names()}


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def pkg(small_sample: Path, tmp_path: Path) -> Path:
    p = tmp_path / "avatar.arf"
    shutil.copyfile(small_sample, p)
    return p


# --- glTF: the 264-byte GLB --------------------------------------------------------------------
def test_validate_of_a_264_byte_glb_asking_for_1_6_gib_reports_the_limit(pkg: Path, tmp_path: Path) -> None:
    entries = entries_of(pkg)
    entries["meshes/body.glb"] = zero_filled_bomb()
    bomb = tmp_path / "bomb.arf"
    write_package(bomb, entries)
    before = digest(bomb)
    report = runs_cheaply(lambda: validate_package(bomb))
    errors = [e for e in report.errors if "meshes/body.glb" in e.path or "meshes/body.glb" in e.message]
    assert errors and all(e.code == "limit_exceeded" for e in errors)
    assert any("max_gltf_expansion" in e.message for e in errors)
    refused_cheaply(LimitExceeded, lambda: Avatar.load(bomb))
    assert digest(bomb) == before


# --- N data items on one DEFLATE entry ---------------------------------------------------------
def _many_items_on_one_entry(pkg: Path, tmp_path: Path, n: int) -> Path:
    entries = entries_of(pkg)
    rng = np.random.default_rng(5)
    # 4 MiB of float32 that deflates about 2x: far under the ratio cap, costly to inflate.
    values = rng.integers(0, 256, size=(1024, 1024), dtype=np.uint8).astype(np.float32)
    entries["data/shared.bin"] = encode_tensor(values)
    doc = json.loads(entries["arf.json"])
    first = max(d["id"] for d in doc["data"]) + 1
    doc["data"] += [{"id": first + k, "name": f"slice{k}", "type": "application/mpeg.arf.dense",
                     "uri": "data/shared.bin"} for k in range(n)]
    entries["arf.json"] = json.dumps(doc).encode()
    out = tmp_path / "shared.arf"
    write_package(out, entries, compress={"data/shared.bin": True})
    return out


@pytest.mark.slow
def test_many_items_on_one_deflate_entry_inflate_it_once(pkg: Path, tmp_path: Path) -> None:
    n = 400  # 400 x 4 MiB = 1.6 GB of inflation before, one entry's worth now
    bomb = _many_items_on_one_entry(pkg, tmp_path, n)
    data = bomb.read_bytes()
    with ZipReader(bomb) as r:
        assert not r.info("data/shared.bin").is_stored
    report = runs_cheaply(lambda: validate_package(data))
    assert report.ok, report.errors
    assert report.items_checked >= n
    counted = CountingFile(data)
    validate_package(counted)
    assert counted.bytes_read < 3 * len(data)  # every entry read about once, not 400 times


def test_keep_read_inflates_an_entry_once_and_releases_it(pkg: Path, tmp_path: Path) -> None:
    bomb = _many_items_on_one_entry(pkg, tmp_path, 3)
    with ZipReader(bomb) as r:
        r.keep_read({"data/shared.bin"})
        first = r.read("data/shared.bin")
        assert r.read("data/shared.bin") is first
        r.release_kept()
        assert r.read("data/shared.bin") == first
        assert r.inflations["data/shared.bin"] == 2


# --- the per-load budget -------------------------------------------------------------------------
def test_load_budget_stops_a_load_that_reads_and_decodes_too_much(pkg: Path) -> None:
    with Package.open(pkg) as p:
        size = p.reader.file_size
    loaded = Avatar.load(pkg)  # within the default budget
    assert loaded.meshes
    tight = Limits(expansion_exempt_below=1, max_load_expansion=1.0)
    err = refused_cheaply(LimitExceeded, lambda: Avatar.load(pkg, limits=tight))
    assert err.limit == "max_load_expansion" and f"{size}-byte package" in str(err)
    err = refused_cheaply(LimitExceeded, lambda: Avatar.load(pkg, limits=Limits(max_load_bytes=1024)))
    assert err.limit == "max_load_bytes"


# --- the 71 KB track with 4 million warnings ------------------------------------------------------
def warning_bomb(units: int = DEFAULT_LIMITS.max_aau_units - 1) -> bytes:
    """CONFIG, then header-only units of unknown types with the reserved bit: two warnings each."""
    rnd = random.Random(3)
    plain = bytes([(100 << 1) | 1]) + struct.pack(">I", 0)
    blocks, rest = divmod(units, 100)  # one unit in 100 of a random type, so it deflates ~140x
    body = b"".join(bytes([(rnd.randrange(64, 127) << 1) | 1]) + b"\0\0\0\0" + plain * 99 for _ in range(blocks))
    return encode_unit(ConfigUnit(0, "arf-face-v1", 30.0)) + body + plain * rest


@pytest.mark.slow
def test_track_with_millions_of_warnings_costs_bounded_memory_and_time(pkg: Path, tmp_path: Path) -> None:
    stream = warning_bomb()
    packed = len(zlib.compress(stream, 9))
    assert packed < 100 * 1024 and len(stream) / packed < DEFAULT_LIMITS.max_compression_ratio
    entries = entries_of(pkg)
    entries["animations/joints.bin"] = stream  # libarf's undeclared track: validated as a stream
    bomb = tmp_path / "warnings.arf"
    write_package(bomb, entries, compress={"animations/joints.bin": True})
    with ZipReader(bomb) as r:
        assert r.info("animations/joints.bin").compressed_size < 100 * 1024  # the 71 KB
    before = digest(bomb)
    report = runs_cheaply(lambda: validate_package(bomb))
    [error] = [e for e in report.errors if e.path == "animations/joints.bin"]
    assert error.code == "limit_exceeded" and "max_aau_skipped_units" in error.message
    stream_warnings = [w for w in report.warnings if w.path == "animations/joints.bin"]
    assert len(stream_warnings) <= 25
    err = refused_cheaply(LimitExceeded, lambda: decode_track(stream))
    assert err.limit == "max_aau_skipped_units"
    assert digest(bomb) == before


def test_warnings_beyond_the_cap_are_counted_not_kept() -> None:
    stream = warning_bomb(5_000)  # 10,000 warnings, under the skipped-unit limit
    track = runs_cheaply(lambda: decode_track(stream))
    assert len(track.warnings) == DEFAULT_LIMITS.max_warnings_kept
    assert track.warning_count == 10_000
    # the kept ones are the first in stream order
    units = [w.unit for w in track.warnings]
    assert units == sorted(units) and units[-1] == DEFAULT_LIMITS.max_warnings_kept // 2
    few = decode_track(stream, limits=Limits(max_warnings_kept=10))
    assert len(few.warnings) == 10 and few.warning_count == 10_000
