"""`--trust` on the command line (issue 10 items 1 and 2): names are not files, and with a trust
policy the commands use the package only through verification."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from click.testing import CliRunner

from arfsec.cli import app
from arfsec.security import sign_package
from tests.security.helpers import ALICE, MALLORY, snapshot
from tests.security.hostile import evil_twin

runner = CliRunner()
ENV = {"ARFSEC_PASSPHRASE": "test passphrase"}


def arf(*args: str):  # type: ignore[no-untyped-def]
    return runner.invoke(app, list(args), env=ENV, catch_exceptions=False)


@pytest.fixture
def mallory_pkg(signed: Path) -> Path:
    sign_package(signed, MALLORY, replace=True, name="alice/robot", version="1.0.0")
    return signed


def test_a_pem_named_like_a_key_in_the_working_directory_is_not_trusted(
        mallory_pkg: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # The attacker ships the package next to a PEM called "alice" holding their own key.
    d = mallory_pkg.parent
    (d / "alice").write_bytes(MALLORY.public_key.to_pem())
    monkeypatch.chdir(d)
    before = snapshot(d)
    res = arf("verify", mallory_pkg.name, "--trust", "alice", "--json")
    assert res.exit_code == 6 and json.loads(res.stdout)["error"] == "key_not_found"  # no keystore key "alice"
    assert arf("keys", "generate", "alice").exit_code == 0  # now the real alice is in the keystore
    res = arf("verify", mallory_pkg.name, "--trust", "alice", "--json")
    body = json.loads(res.stdout)
    assert res.exit_code == 3 and body["status"] == "valid_untrusted" and not body["trusted"]
    assert snapshot(d) == before
    # the same rule for every option that takes a key or a file: --recipient "verifier" is the
    # keystore's key, never ./verifier (the attacker's x25519 key, to which the templates would be sealed)
    import numpy as np

    from tests.security.helpers import VERIFIER

    (d / "verifier").write_bytes(VERIFIER.public_key.to_pem())
    np.save(d / "face.npy", np.ones(8, dtype=np.float32))
    before = snapshot(d)
    res = arf("auth-features", "set", mallory_pkg.name, "--face", "face.npy", "--recipient", "verifier", "--json")
    assert res.exit_code == 6 and json.loads(res.stdout)["error"] == "key_not_found"
    res = arf("protect", mallory_pkg.name, "-o", "p.arf", "--items", "lod:low_quality", "--recipient", "verifier",
              "--json")
    assert res.exit_code == 6 and json.loads(res.stdout)["error"] == "key_not_found"
    assert snapshot(d) == before
    # a path is a path: with a separator, or given as --trust-file
    assert arf("verify", mallory_pkg.name, "--trust", "./alice").exit_code == 0
    assert arf("verify", mallory_pkg.name, "--trust-file", "alice").exit_code == 0


def test_cat_and_unpack_with_trust_refuse_bytes_that_differ_from_the_signed_ones(
        signed: Path, tmp_path: Path) -> None:
    pem = tmp_path / "alice.pem"
    pem.write_bytes(ALICE.public_key.to_pem())
    good = arf("cat", str(signed), "meshes/body_low.glb", "--trust-file", str(pem))
    assert good.exit_code == 0
    evil = evil_twin(signed, tmp_path / "evil.arf", "meshes/body_low.glb")
    os.replace(evil, signed)
    before = snapshot(tmp_path)
    plain = runner.invoke(app, ["cat", str(signed), "meshes/body_low.glb"])
    assert plain.exit_code == 0 and plain.stdout_bytes != good.stdout_bytes  # CRC-32 alone is fooled
    res = runner.invoke(app, ["cat", str(signed), "meshes/body_low.glb", "--trust-file", str(pem)])
    assert res.exit_code == 4 and res.stdout_bytes == b""
    res = arf("unpack", str(signed), "-o", str(tmp_path / "out"), "--trust-file", str(pem), "--json")
    assert res.exit_code == 4 and json.loads(res.stdout)["error"] == "hash_mismatch"
    assert snapshot(tmp_path) == before and not (tmp_path / "out").exists()


def test_animate_with_trust_refuses_an_untrusted_package(mallory_pkg: Path, tmp_path: Path) -> None:
    pem = tmp_path / "alice.pem"
    pem.write_bytes(ALICE.public_key.to_pem())
    out = tmp_path / "wave.npz"
    before = snapshot(tmp_path)
    res = arf("animate", str(mallory_pkg), "wave", "-o", str(out), "--trust-file", str(pem), "--json")
    assert res.exit_code == 3 and json.loads(res.stdout)["error"] == "untrusted_signer"
    assert snapshot(tmp_path) == before


def test_animate_with_trust_plays_a_trusted_package(signed: Path, tmp_path: Path) -> None:
    from arfsec.sample.motion import body_track
    from arfsec.sample.skeleton import humanoid_joints

    pem = tmp_path / "alice.pem"
    pem.write_bytes(ALICE.public_key.to_pem())
    stream = tmp_path / "body.aau"
    stream.write_bytes(body_track(humanoid_joints(65), "urn:mpeg:avatar:animation:body:2024").data)
    res = arf("animate", str(signed), str(stream), "-o", str(tmp_path / "a.npz"), "--lod", "low_quality",
              "--trust-file", str(pem), "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["frames"] == 181


def test_animate_with_trust_opens_protected_items_from_the_verified_document(signed: Path, tmp_path: Path) -> None:
    from arfsec.sample.motion import body_track
    from arfsec.sample.skeleton import humanoid_joints

    assert arf("keys", "generate", "viewer", "--type", "x25519").exit_code == 0
    paid = tmp_path / "paid.arf"
    res = arf("protect", str(signed), "-o", str(paid), "--items", "lod:low_quality", "--recipient", "viewer")
    assert res.exit_code == 0, res.output
    sign_package(paid, ALICE, name="alice/robot", version="1.0.0")
    pem = tmp_path / "alice.pem"
    pem.write_bytes(ALICE.public_key.to_pem())
    stream = tmp_path / "body.aau"
    stream.write_bytes(body_track(humanoid_joints(65), "urn:mpeg:avatar:animation:body:2024").data)
    res = arf("animate", str(paid), str(stream), "-o", str(tmp_path / "a.npz"), "--lod", "low_quality",
              "--key", "viewer", "--trust-file", str(pem), "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["frames"] == 181


def test_a_stream_file_named_like_a_stored_track_does_not_replace_it(tmp_path: Path,
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    from arfsec.sample.build import SampleOptions, generate_sample
    from arfsec.sample.motion import face_track

    pkg = tmp_path / "a.arf"
    generate_sample(pkg, SampleOptions(vertices=1200, animation=True))
    # the attacker's stream, planted where the track's entry name resolves as a relative path
    (tmp_path / "animations").mkdir()
    (tmp_path / "animations" / "body.aau").write_bytes(face_track(52).data)
    monkeypatch.chdir(tmp_path)
    res = arf("animate", "a.arf", "animations/body.aau", "-o", "d.npz", "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["stream"] == "animations/body.aau" and json.loads(res.stdout)["frames"] == 181
    bare = arf("animate", "a.arf", "nothing.aau", "-o", "e.npz", "--json")
    assert bare.exit_code == 2 and not (tmp_path / "e.npz").exists()  # a bare name is never a file
    explicit = arf("animate", "a.arf", "./animations/body.aau", "-o", "f.npz", "--json")
    assert explicit.exit_code == 0, explicit.output
    assert json.loads(explicit.stdout)["frames"] != 181  # the file, asked for by its path
