"""`arf animate --backend`: every backend writes the same frames, and the summary says which ran."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from arfsec.animate.skin import numba_available
from arfsec.cli import app
from arfsec.sample.motion import body_track
from arfsec.sample.skeleton import humanoid_joints

runner = CliRunner()


@pytest.fixture
def body_stream(tmp_path):
    stream = tmp_path / "body.aau"
    stream.write_bytes(body_track(humanoid_joints(65), "urn:mpeg:avatar:animation:body:2024").data)
    return stream


def _animate(package, stream, out, *extra, env=None):
    res = runner.invoke(app, ["animate", str(package), str(stream), "-o", str(out), "--json", *extra], env=env)
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    with np.load(out) as npz:
        return summary, npz["positions"].copy()


def test_every_backend_writes_the_same_frames(small_sample, body_stream, tmp_path, monkeypatch):
    backends = ["numpy"] + (["numba"] if numba_available() else [])
    results = {b: _animate(small_sample, body_stream, tmp_path / f"{b}.npz", "--backend", b) for b in backends}
    for b, (summary, _) in results.items():
        assert summary["backend"] == b and summary["frames"] == 181
    base = results["numpy"][1]
    assert np.abs(base[30] - base[0]).max() > 0.05  # the arm moves: the comparison is not of rest poses
    for _, positions in results.values():
        assert np.abs(positions - base).max() < 1e-4
    # 181 frames of 3,000 vertices are far below what pays for loading numba: auto picks numpy
    # (in a fresh process; here the numba run above has loaded it already, which auto would use)
    monkeypatch.setattr("arfsec.animate.skin._numba_loaded", lambda: False)
    summary, _ = _animate(small_sample, body_stream, tmp_path / "auto.npz", env={"ARFSEC_BACKEND": ""})
    assert summary["backend"] == "numpy"


def test_environment_sets_the_default(small_sample, body_stream, tmp_path):
    summary, _ = _animate(small_sample, body_stream, tmp_path / "env.npz", env={"ARFSEC_BACKEND": "numpy"})
    assert summary["backend"] == "numpy"


def test_bad_backend_is_refused_before_anything_is_written(small_sample, body_stream, tmp_path):
    out = tmp_path / "x.npz"
    before = small_sample.read_bytes()
    res = runner.invoke(app, ["animate", str(small_sample), str(body_stream), "-o", str(out), "--backend", "gpu",
                              "--json"])
    assert res.exit_code == 2
    assert json.loads(res.stdout)["error"] == "usage" and "gpu" in res.stdout
    assert not out.exists() and small_sample.read_bytes() == before
    res = runner.invoke(app, ["animate", str(small_sample), str(body_stream), "-o", str(out), "--json"],
                        env={"ARFSEC_BACKEND": "gpu"})
    assert res.exit_code == 2 and "ARFSEC_BACKEND" in res.stdout
    assert not out.exists()
