import json

import numpy as np
from click.testing import CliRunner

from arfsec.cli import app
from arfsec.codec.gltf import load_gltf
from arfsec.codec.png import decode_png
from arfsec.sample.motion import body_track, face_track
from arfsec.sample.skeleton import humanoid_joints

runner = CliRunner()


def test_animate_npz_with_previews(small_sample, tmp_path):
    stream = tmp_path / "body.aau"
    stream.write_bytes(body_track(humanoid_joints(65), "urn:mpeg:avatar:animation:body:2024").data)
    out = tmp_path / "frames.npz"
    res = runner.invoke(app, ["animate", str(small_sample), str(stream), "-o", str(out), "--preview",
                              str(tmp_path / "prev"), "--preview-frames", "3", "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["frames"] == 181 and summary["duration"] == 6.0
    with np.load(out) as npz:
        assert npz["positions"].shape == (181, summary["vertices"], 3)
        assert npz["times"][-1] == 6.0 and npz["ticks"][-1] == 180
        moved = np.abs(npz["positions"][30] - npz["positions"][0]).max()
    assert moved > 0.05  # the wave lifts the arm
    pngs = sorted((tmp_path / "prev").glob("*.png"))
    assert len(pngs) == 3
    img = decode_png(pngs[1].read_bytes())
    assert img.shape == (512, 512, 3) and (img < 240).any()


def test_animate_glb_is_a_morph_animation(small_sample, tmp_path):
    stream = tmp_path / "face.aau"
    stream.write_bytes(face_track(52).data)
    out = tmp_path / "frames.glb"
    res = runner.invoke(app, ["animate", str(small_sample), str(stream), "-o", str(out)])
    assert res.exit_code == 0, res.output
    asset = load_gltf(out.read_bytes())
    prims = asset.mesh_primitives(0)
    assert len(prims[0].targets) == 61


def test_animate_refuses_bad_requests(small_sample, tmp_path):
    res = runner.invoke(app, ["animate", str(small_sample), "nope", "-o", str(tmp_path / "x.npz")])
    assert res.exit_code == 2
    res = runner.invoke(app, ["animate", str(small_sample), "x.aau", "-o", str(tmp_path / "x.txt")])
    assert res.exit_code == 2
    bad = tmp_path / "bad.aau"
    bad.write_bytes(face_track(52).data[:-3])  # truncated
    res = runner.invoke(app, ["animate", str(small_sample), str(bad), "-o", str(tmp_path / "x.npz"), "--json"])
    assert res.exit_code == 1
    assert json.loads(res.stdout)["error"] == "stream"
    assert not (tmp_path / "x.npz").exists()


def test_animate_a_stored_sequence(tmp_path):
    from arfsec.sample.build import SampleOptions, generate_sample

    pkg = tmp_path / "a.arf"
    generate_sample(pkg, SampleOptions(vertices=1200, animation=True))
    res = runner.invoke(app, ["animate", str(pkg), "body", "--sequence", "dance", "-o", str(tmp_path / "d.npz"),
                              "--json"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert s["frames"] == 120 and s["stream"] == "animations/body.aau"
    with np.load(tmp_path / "d.npz") as npz:
        assert npz["ticks"][0] == 61 and npz["ticks"][-1] == 180
    res = runner.invoke(app, ["animate", str(pkg), "body", "--sequence", "nope", "-o", str(tmp_path / "e.npz")])
    assert res.exit_code == 2


def test_animate_protected_lod_needs_policy_and_key(tmp_path, monkeypatch):
    from arfsec.sample.build import SampleOptions, generate_sample
    from arfsec.security.keystore import Keystore
    from arfsec.security.package_protect import protect_package

    monkeypatch.setenv("ARFSEC_HOME", str(tmp_path / "home"))
    monkeypatch.setenv("ARFSEC_PASSPHRASE", "test passphrase")
    store = Keystore(scrypt_n=2**4)
    store.generate("vera", "x25519", passphrase=b"test passphrase")
    store.generate("mallory", "x25519", passphrase=b"test passphrase")
    pkg = tmp_path / "a.arf"
    doc = generate_sample(pkg, SampleOptions(vertices=1200, animation=True))
    protect_package(pkg, tmp_path / "p.arf", "lod:high_quality", recipients=[store.public_key("vera")], group=True)
    licensee = tmp_path / "vera.json"
    licensee.write_text(json.dumps({"subject": "vera", "verified_age": 29, "licenses": [doc.metadata.id]}))
    other = tmp_path / "mallory.json"
    other.write_text(json.dumps({"subject": "mallory", "verified_age": 35}))
    base = ["animate", str(tmp_path / "p.arf"), "body", "--sequence", "wave", "--access", "public", "--json"]
    ok = runner.invoke(app, [*base, "--key", "vera", "--claims", str(licensee), "-o", str(tmp_path / "v.npz")])
    assert ok.exit_code == 0, ok.output
    decided = [d["action"] for d in json.loads(ok.stdout)["policy"]]
    assert decided == ["animate", "get-key"]
    denied = runner.invoke(app, [*base, "--key", "mallory", "--claims", str(other), "-o", str(tmp_path / "m.npz")])
    assert denied.exit_code == 5
    assert json.loads(denied.stdout)["rule"] == "default-deny"
    no_key = runner.invoke(app, [*base, "--claims", str(licensee), "-o", str(tmp_path / "n.npz")])
    assert no_key.exit_code == 5 and json.loads(no_key.stdout)["error"] == "not_licensed"
    assert not (tmp_path / "m.npz").exists() and not (tmp_path / "n.npz").exists()


def test_animate_previews_from_each_view(small_sample, tmp_path):
    stream = tmp_path / "body.aau"
    stream.write_bytes(body_track(humanoid_joints(65), "urn:mpeg:avatar:animation:body:2024").data)
    prev = tmp_path / "prev"
    res = runner.invoke(app, ["animate", str(small_sample), str(stream), "-o", str(tmp_path / "f.glb"), "--preview",
                              str(prev), "--preview-frames", "2", "--view", "front", "--view", "side",
                              "--view", "three-quarter", "--json"])
    assert res.exit_code == 0, res.output
    names = sorted(p.name for p in prev.glob("*.png"))
    assert names == sorted(f"frame_{t:06d}{v}.png" for t in (0, 180) for v in ("", "_side", "_three-quarter"))
    assert sorted(json.loads(res.stdout)["previews"]) == sorted(str(prev / n) for n in names)
    filled = {}
    for n in names:
        img = decode_png((prev / n).read_bytes())
        body = np.any(img != 250, axis=2)
        # solid: the rows through the figure are filled between its outline, not speckled
        rows = body.any(axis=1)
        filled[n] = body.sum() / max(1, rows.sum())
        assert body.sum() > 3000
    assert filled["frame_000000.png"] > filled["frame_000000_side.png"]  # arms out: wider from the front


def test_animate_refuses_an_unknown_view(small_sample, tmp_path):
    stream = tmp_path / "face.aau"
    stream.write_bytes(face_track(52).data)
    res = runner.invoke(app, ["animate", str(small_sample), str(stream), "-o", str(tmp_path / "x.npz"), "--preview",
                              str(tmp_path / "prev"), "--view", "top", "--json"])
    assert res.exit_code == 2
    assert "top" in json.loads(res.stdout)["message"]
    assert not (tmp_path / "x.npz").exists() and not (tmp_path / "prev").exists()
