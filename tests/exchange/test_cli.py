"""`arf import` and `arf export`: options, --json output, exit codes."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

from arfsec.cli import app
from arfsec.codec.gltf import load_gltf
from arfsec.package import Package
from tests.exchange.conftest import model_path

runner = CliRunner()


def run(*args: str):  # type: ignore[no-untyped-def]
    return runner.invoke(app, list(args), catch_exceptions=False)


def test_import_then_export_with_json(gltf_dir: Path, tmp_path: Path) -> None:
    pkg, out = tmp_path / "fig.arf", tmp_path / "fig.glb"
    res = run("import", str(model_path(gltf_dir, "RiggedFigure")), "-o", str(pkg), "--age", "30",
              "--name", "Figure", "--gender", "neutral", "--json")
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["ok"] is True and summary["name"] == "Figure" and summary["format"] == "glTF 2.0"
    assert summary["counts"]["joints"] == 19
    # two keys 1.25 s apart: sampled at 30 Hz and at both keys, not reduced to a pose and a jump
    assert summary["tracks"][0]["frames"] == 39 and summary["tracks"][0]["keys"] == 2
    with Package.open(pkg) as p:
        md = p.document.metadata
        assert (md.name, md.age, md.gender) == ("Figure", 30, "neutral")
    res = run("export", str(pkg), "-o", str(out), "--json")
    assert res.exit_code == 0, res.output
    info = json.loads(res.stdout)
    assert info["counts"]["skins"] == 1 and info["counts"]["animations"] == 1
    assert len(load_gltf(out.read_bytes()).json["animations"]) == 1
    assert run("validate", "--strict", str(pkg)).exit_code == 0


def test_human_output_and_rate(vrm_dir: Path, gltf_dir: Path, tmp_path: Path) -> None:
    res = run("import", str(vrm_dir / "VRMC_vrm_expressions_isBinary_Overrides.vrm"), "-o", str(tmp_path / "v.arf"))
    assert res.exit_code == 0
    assert "from VRM 1.0" in res.stdout and "avatarPermission=everyone" in res.stdout
    res = run("import", str(model_path(gltf_dir, "SimpleSkin")), "-o", str(tmp_path / "s.arf"), "--rate", "10",
              "--json")
    assert json.loads(res.stdout)["tracks"][0]["timescale"] == 10
    res = run("export", str(tmp_path / "s.arf"), "-o", str(tmp_path / "s.glb"))
    assert res.exit_code == 0 and "1 animations" in res.stdout


def test_errors_and_exit_codes(tmp_path: Path) -> None:
    assert run("import", str(tmp_path / "missing.glb"), "-o", str(tmp_path / "x.arf")).exit_code == 2
    assert run("export", str(tmp_path / "missing.arf"), "-o", str(tmp_path / "x.glb")).exit_code == 2
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"glTF\x02\x00\x00\x00\xff\x00\x00\x00")
    res = run("import", str(bad), "-o", str(tmp_path / "x.arf"), "--json")
    assert res.exit_code == 1
    err = json.loads(res.stdout)
    assert err["ok"] is False and err["error"] == "gltf" and "header declares" in err["message"]
    assert not (tmp_path / "x.arf").exists()
    assert run("import", str(bad), "-o", str(tmp_path / "x.arf"), "--age", "-3").exit_code == 2
