"""`arf stream` and `arf tracks`: byte-exact vectors, JSON round trips, exit codes."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from arfsec.animate.frameworks import ARKIT_URN
from arfsec.cli import app
from arfsec.sample.build import BODY_URN
from arfsec.stream import (
    BlendshapeUnit,
    ConfigUnit,
    JointUnit,
    UnknownUnit,
    decode_stream,
    encode_stream,
    units_to_json,
)

runner = CliRunner()
GOOD = ["config.aau", "blendshape_conf.aau", "blendshape.aau", "joint.aau", "joint_velocity.aau",
        "landmark_2d.aau", "landmark_3d_vel_conf.aau", "texture.aau"]
EYE = np.eye(4, dtype=np.float32).reshape(16)


def run(*args: str | Path) -> Any:
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def face_stream(frames: int = 31) -> bytes:
    units = [ConfigUnit(0, ARKIT_URN, 30.0)] + [BlendshapeUnit(f, 0, [24], [f / frames]) for f in range(frames)]
    return encode_stream(units)


def bad_body_stream() -> bytes:
    return encode_stream([ConfigUnit(0, BODY_URN, 30.0), JointUnit(0, 0, [70], EYE[None])])


@pytest.fixture
def pkg(small_sample: Path, tmp_path: Path) -> Path:
    p = tmp_path / "avatar.arf"
    shutil.copyfile(small_sample, p)
    return p


# --- the shared vectors -----------------------------------------------------------------------
def vector_inputs(vectors_dir: Path) -> dict[str, list[dict[str, Any]]]:
    """The JSON `arf stream encode` needs for each good vector file, from vectors.json alone."""
    v = {e["file"]: e for e in json.loads((vectors_dir / "vectors.json").read_text())}
    config = v["config.aau"]["decoded"]
    unknown = dict(v["unknown_type_17.aau"]["decoded"])
    unknown.pop("note", None)
    unknown["payload"] = v["unknown_type_17.aau"]["unit_hex"][10:]  # after the 5-byte header
    inputs = {"config.aau": [config]}
    inputs |= {name: [config, v[name]["decoded"]] for name in GOOD[1:]}
    inputs["unknown_type_17.aau"] = [config, unknown]
    inputs["stream_all.aau"] = [config] + [v[name]["decoded"] for name in GOOD[1:]] + [unknown]
    return inputs


def test_encode_reproduces_every_vector_byte_exactly(vectors_dir: Path, tmp_path: Path) -> None:
    for name, units in vector_inputs(vectors_dir).items():
        src = tmp_path / f"{name}.json"
        src.write_text(json.dumps(units))
        res = run("stream", "encode", src, "-o", tmp_path / name, "--json")
        assert res.exit_code == 0, res.output
        assert (tmp_path / name).read_bytes() == (vectors_dir / name).read_bytes(), name
        assert json.loads(res.stdout)["units"] == len(units)


def test_dump_json_is_units_to_json_and_round_trips(vectors_dir: Path, tmp_path: Path) -> None:
    for name in [*GOOD, "unknown_type_17.aau", "stream_all.aau"]:
        data = (vectors_dir / name).read_bytes()
        res = run("stream", "dump", "--json", vectors_dir / name)
        assert res.exit_code == 0
        dumped = json.loads(res.stdout)
        assert dumped == units_to_json(decode_stream(data, keep_unknown=True).units)
        (tmp_path / "d.json").write_text(res.stdout)
        assert run("stream", "encode", tmp_path / "d.json", "-o", tmp_path / "again.aau").exit_code == 0
        assert (tmp_path / "again.aau").read_bytes() == data, name
    # One object per AAU: the last one of each vector is its `decoded` value.
    v = {e["file"]: e for e in json.loads((vectors_dir / "vectors.json").read_text())}
    for name in GOOD:
        assert json.loads(run("stream", "dump", "--json", vectors_dir / name).stdout)[-1] == v[name]["decoded"]


@pytest.mark.parametrize(("name", "offset"), [("bad_truncated_header.aau", 49), ("bad_length_past_end.aau", 49),
                                              ("bad_count_overflows_payload.aau", 61),
                                              ("bad_sample_before_config.aau", 0),
                                              ("bad_timestamp_decreases.aau", 74), ("bad_nan_weight.aau", 65)])
def test_bad_vectors_are_invalid_with_their_offset(vectors_dir: Path, name: str, offset: int) -> None:
    res = run("stream", "validate", "--json", vectors_dir / name)
    assert res.exit_code == 1
    report = json.loads(res.stdout)
    assert report["valid"] is False and report["error"]["offset"] == offset
    dumped = run("stream", "dump", "--json", vectors_dir / name)
    assert dumped.exit_code == 1 and json.loads(dumped.stdout)["offset"] == offset


# --- stream commands without ../shared --------------------------------------------------------
def test_dump_table_and_round_trip(tmp_path: Path) -> None:
    data = face_stream(5) + encode_stream([UnknownUnit(17, -1, b"\x00\x01")])
    src = tmp_path / "s.aau"
    src.write_bytes(data)
    table = run("stream", "dump", src, "--limit", "3")
    assert table.exit_code == 0
    assert "CONFIG" in table.stdout and "BLENDSHAPE" in table.stdout and "24=0.2" in table.stdout
    assert "4 more units" in table.stdout
    (tmp_path / "s.json").write_text(run("stream", "dump", "--json", src).stdout)
    assert run("stream", "encode", tmp_path / "s.json", "-o", tmp_path / "t.aau").exit_code == 0
    assert (tmp_path / "t.aau").read_bytes() == data


def test_encode_refuses_bad_input_and_writes_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out.aau"
    cases = {
        "not_json.json": "[{",
        "bad_shape.json": json.dumps([{"type": "CONFIG", "timestamp": 0}]),
        "no_config_first.json": json.dumps([{"type": "BLENDSHAPE", "timestamp": 0, "set": 0,
                                             "entries": [{"index": 0, "weight": 1.0}]}]),
    }
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
        res = run("stream", "encode", tmp_path / name, "-o", out, "--json")
        assert res.exit_code == 1, name
        assert json.loads(res.stdout)["ok"] is False
        assert not out.exists()
    assert run("stream", "encode", tmp_path / "missing.json", "-o", out).exit_code == 2


def test_validate_against_an_avatar(pkg: Path, tmp_path: Path) -> None:
    good, bad = tmp_path / "good.aau", tmp_path / "bad.aau"
    good.write_bytes(face_stream())
    bad.write_bytes(bad_body_stream())
    res = run("stream", "validate", good, "--avatar", pkg, "--json")
    assert res.exit_code == 0
    report = json.loads(res.stdout)
    assert report["valid"] and report["samples"]["blendshape"] == 31 and report["duration"] == 1.0
    assert "valid" in run("stream", "validate", good).stdout
    strict = run("stream", "validate", bad, "--avatar", pkg, "--json")
    assert strict.exit_code == 1
    error = json.loads(strict.stdout)["error"]
    assert error["offset"] == len(encode_stream([ConfigUnit(0, BODY_URN, 30.0)])) + 14
    assert "joint index 70" in error["message"]
    lenient = run("stream", "validate", bad, "--avatar", pkg, "--lenient", "--json")
    assert lenient.exit_code == 0 and "joint index 70" in json.loads(lenient.stdout)["warnings"][0]["message"]
    assert run("stream", "validate", bad).exit_code == 0  # no avatar: structure only
    assert run("stream", "validate", tmp_path / "missing.aau").exit_code == 2


# --- tracks -----------------------------------------------------------------------------------
def test_tracks_add_list_extract(pkg: Path, tmp_path: Path) -> None:
    stream = tmp_path / "smile.aau"
    stream.write_bytes(face_stream())
    res = run("tracks", "add", pkg, "smile", stream, "--sequence", "smile:0:30", "-s", "start:0:5", "--json")
    assert res.exit_code == 0, res.output
    added = json.loads(res.stdout)
    assert added["uri"] == "animations/smile.aau" and added["signatureInvalidated"] is True
    listed = json.loads(run("tracks", "list", pkg, "--json").stdout)
    [track] = listed["tracks"]
    assert track["name"] == "smile" and [s["name"] for s in track["sequences"]] == ["smile", "start"]
    table = run("tracks", "list", pkg)
    assert "animations/smile.aau" in table.stdout and "smile [0, 30]" in table.stdout
    out = tmp_path / "out.aau"
    assert run("tracks", "extract", pkg, "smile", "-o", out).exit_code == 0
    assert out.read_bytes() == stream.read_bytes()
    human = run("tracks", "add", pkg, "smile", stream, "--replace")
    assert human.exit_code == 0 and "replaced track smile" in human.stdout
    assert "no longer verifies" in human.stderr
    assert run("validate", "--strict", pkg).exit_code == 0


def test_tracks_exit_codes(pkg: Path, tmp_path: Path) -> None:
    good, bad = tmp_path / "good.aau", tmp_path / "bad.aau"
    good.write_bytes(face_stream())
    bad.write_bytes(bad_body_stream())
    original = pkg.read_bytes()
    refused = run("tracks", "add", pkg, "wave", bad, "--json")
    assert refused.exit_code == 1
    assert json.loads(refused.stdout)["error"] == "stream" and pkg.read_bytes() == original
    assert run("tracks", "add", pkg, "../evil", good).exit_code == 2
    assert run("tracks", "add", pkg, "smile", good, "--sequence", "smile:0").exit_code == 2
    assert run("tracks", "add", pkg, "smile", good, "--sequence", "smile:0:99").exit_code == 2
    assert pkg.read_bytes() == original
    assert run("tracks", "add", pkg, "smile", good).exit_code == 0
    assert run("tracks", "add", pkg, "smile", good).exit_code == 2  # exists: needs --replace
    assert run("tracks", "extract", pkg, "nope", "-o", tmp_path / "x.aau").exit_code == 2
    assert run("tracks", "list", tmp_path / "missing.arf").exit_code == 2
    assert run("tracks").exit_code == 2 and run("stream").exit_code == 2
