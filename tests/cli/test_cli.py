import json
import subprocess
import sys

import pytest
from click.testing import CliRunner

from arfsec.cli import app
from arfsec.container import ZipReader, write_package
from tests.container.craft import Member, build

runner = CliRunner()


def run(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


def test_validate_exit_codes_and_json(small_sample, tmp_path):
    ok = run("validate", "--strict", str(small_sample))
    assert ok.exit_code == 0, ok.output
    assert "valid" in ok.output
    js = run("validate", "--json", str(small_sample))
    report = json.loads(js.stdout)
    assert report["valid"] is True and report["lodsChecked"] == 2
    with ZipReader(small_sample) as r:
        entries = {n: r.read(n) for n in r.names()}
    doc = json.loads(entries["arf.json"])
    doc["components"]["skins"][0]["mesh"] = 99
    doc["components"]["nodes"][3]["parent"] = 999
    entries["arf.json"] = json.dumps(doc).encode()
    bad = tmp_path / "bad.arf"
    write_package(bad, entries)
    res = run("validate", "--json", str(bad))
    assert res.exit_code == 1
    problems = json.loads(res.stdout)["errors"]
    paths = {p["path"] for p in problems}
    assert {"$.components.skins[0].mesh", "$.components.nodes[3].parent"} <= paths
    assert run("validate", str(tmp_path / "missing.arf")).exit_code == 2
    assert run("validate", "--bogus-flag", str(bad)).exit_code == 2


def test_inspect_json_and_tree(small_sample):
    res = run("inspect", "--json", str(small_sample))
    assert res.exit_code == 0
    info = json.loads(res.stdout)
    assert [lod["name"] for lod in info["assets"][0]["lods"]] == ["high_quality", "low_quality"]
    assert info["license"]["avatarPermission"] == "everyone"
    assert info["skeletonJoints"] == {"0": 65}
    tree = run("inspect", str(small_sample))
    assert "LOD high_quality" in tree.stdout and "avatarPermission: everyone" in tree.stdout


def test_cat_writes_exact_bytes(small_sample):
    res = runner.invoke(app, ["cat", str(small_sample), "data/skeleton_ibm.bin"])
    with ZipReader(small_sample) as r:
        assert res.stdout_bytes == r.read("data/skeleton_ibm.bin")
    missing = runner.invoke(app, ["cat", str(small_sample), "nope.bin"])
    assert missing.exit_code == 1


def test_unpack_pack_round_trip_is_byte_identical(small_sample, tmp_path):
    assert run("unpack", str(small_sample), "-o", str(tmp_path / "x")).exit_code == 0
    assert (tmp_path / "x" / "arf.json").is_file()
    assert run("pack", str(tmp_path / "x"), "-o", str(tmp_path / "again.arf")).exit_code == 0
    assert (tmp_path / "again.arf").read_bytes() == small_sample.read_bytes()


@pytest.mark.parametrize("name", ["../evil.txt", "/abs/evil.txt", "a/../../evil.txt", "C:\\win\\evil.txt"])
def test_unpack_never_writes_outside(tmp_path, name):
    hostile = tmp_path / "hostile.arf"
    hostile.write_bytes(build([Member("arf.json", b"{}"), Member(name, b"pwned")]))
    target = tmp_path / "deep" / "target"
    res = run("unpack", str(hostile), "-o", str(target), "--json")
    assert res.exit_code == 1
    assert json.loads(res.stdout)["error"] == "unsafe_path"
    assert not (tmp_path / "evil.txt").exists() and not (tmp_path / "deep" / "evil.txt").exists()
    assert not target.exists() or not any(target.rglob("*"))


def test_schema_is_json_schema():
    res = run("schema")
    schema = json.loads(res.stdout)
    assert schema["$schema"].endswith("2020-12/schema")
    assert "preamble" in schema["properties"]


def test_sample_json(tmp_path):
    out = tmp_path / "s.arf"
    res = run("sample", "-o", str(out), "--vertices", "600", "--joints", "20", "--blendshapes", "4", "--json")
    info = json.loads(res.stdout)
    assert info["ok"] and info["joints"] == 20 and info["blendshapes"] == 4


def test_entry_point_runs_as_a_process(small_sample):
    proc = subprocess.run([sys.executable, "-m", "arfsec", "validate", "--json", str(small_sample)],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["valid"]
    help_ = subprocess.run([sys.executable, "-m", "arfsec", "--help"], capture_output=True, text=True, check=False)
    assert help_.returncode == 0 and "validate" in help_.stdout
