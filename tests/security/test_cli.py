"""The security commands through click's CliRunner: output, --json and exit codes."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from arfsec.cli import app
from tests.security.helpers import ALICE, rewrite

runner = CliRunner()
ENV = {"ARFSEC_PASSPHRASE": "test passphrase"}


def arf(*args: str, input: str | None = None, env: dict[str, str] | None = None):  # type: ignore[no-untyped-def]
    return runner.invoke(app, list(args), input=input, env=ENV if env is None else env, catch_exceptions=False)


@pytest.fixture
def pkg(small_sample: Path, tmp_path: Path) -> Path:
    p = tmp_path / "avatar.arf"
    shutil.copyfile(small_sample, p)
    return p


@pytest.fixture
def alice(tmp_path: Path) -> Path:
    """A keystore key `alice` and its exported public key file."""
    assert arf("keys", "generate", "alice").exit_code == 0
    res = arf("keys", "export", "alice")
    path = tmp_path / "alice.pem"
    path.write_text(res.stdout)
    return path


def test_keys_generate_list_export(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    res = arf("keys", "generate", "rec", "--type", "x25519", "--json")
    info = json.loads(res.stdout)
    assert res.exit_code == 0 and info["type"] == "x25519" and len(info["keyid"]) == 64
    monkeypatch.setattr("arfsec.cli._secrets._interactive", lambda: True)  # as at a terminal
    prompted = arf("keys", "generate", "signer", input="pass one two\npass one two\n", env={})
    assert prompted.exit_code == 0, prompted.output
    listed = json.loads(arf("keys", "list", "--json").stdout)
    assert [k["name"] for k in listed["keys"]] == ["rec", "signer"]
    assert "BEGIN PUBLIC KEY" in arf("keys", "export", "signer").stdout
    jwk = json.loads(arf("keys", "export", "signer", "--jwk").stdout)
    assert jwk["crv"] == "Ed25519" and "d" not in jwk
    assert arf("keys", "export", "rec", "--did").stdout.startswith("did:key:z6LS")
    exported = json.loads(arf("keys", "export", "rec", "--json").stdout)
    assert exported["keyid"] == info["keyid"] and "PRIVATE" not in json.dumps(exported)


def test_keys_usage_errors() -> None:
    assert arf("keys", "generate", "k").exit_code == 0
    again = arf("keys", "generate", "k", "--json")
    assert again.exit_code == 2 and json.loads(again.stdout)["error"] == "key_exists"
    assert arf("keys", "generate", "k2", "--type", "rsa").exit_code == 2
    assert arf("keys", "generate", "k3", "--passphrase", "visible-in-ps").exit_code == 2  # no such option
    assert arf("keys", "export", "nobody").exit_code == 6  # unknown key: credentials
    assert arf("keys", "generate", "../evil").exit_code == 2


def test_sign_and_verify_exit_codes(pkg: Path, alice: Path, tmp_path: Path) -> None:
    assert arf("verify", str(pkg)).exit_code == 4  # not signed
    signed = arf("sign", str(pkg), "--key", "alice", "--name", "alice/robot", "--version", "1.0.0", "--json")
    assert signed.exit_code == 0, signed.output
    assert json.loads(signed.stdout)["signatures"] == 1

    ok = arf("verify", str(pkg), "--trust", str(alice), "--json")
    report = json.loads(ok.stdout)
    assert ok.exit_code == 0 and report["status"] == "trusted" and report["package"]["name"] == "alice/robot"
    untrusted = arf("verify", str(pkg))
    assert untrusted.exit_code == 3 and "NOT trusted" in untrusted.stdout
    assert arf("verify", str(pkg), "--trust", "alice").exit_code == 0  # a keystore name works too
    store = tmp_path / "trust"
    store.mkdir()
    shutil.copy(alice, store / "alice.pem")
    assert arf("verify", str(pkg), "--trust-store", str(store)).exit_code == 0
    assert arf("verify", str(pkg), "--trust", alice.as_uri()).exit_code == 0  # file: URI, pinned
    assert arf("verify", str(pkg), "--trust", str(alice), "--threshold", "2").exit_code == 2
    assert arf("verify", str(pkg), "--trust", str(alice), "--entry", "meshes/body.glb").exit_code == 0
    assert arf("verify", str(tmp_path / "missing.arf")).exit_code == 2

    def flip(entries: dict[str, bytes]) -> None:
        entries["meshes/body.glb"] = b"\0" + entries["meshes/body.glb"][1:]

    rewrite(pkg, flip)
    bad = arf("verify", str(pkg), "--trust", str(alice), "--json")
    assert bad.exit_code == 4
    assert json.loads(bad.stdout)["reasons"][0] == {
        "code": "hash_mismatch", "entry": "meshes/body.glb",
        "message": "entry bytes differ from the signed manifest (sha256): 'meshes/body.glb'"}
    countersign = arf("sign", str(pkg), "--key", "alice")
    assert countersign.exit_code == 4 and "--replace" in countersign.output
    pkg.write_bytes(pkg.read_bytes() + b"junk")  # a byte changed in a signed package: integrity, not "malformed"
    assert arf("verify", str(pkg), "--trust", str(alice)).exit_code == 4


def test_verify_trust_by_did_key(pkg: Path, tmp_path: Path) -> None:
    key_file = tmp_path / "alice.key.pem"
    key_file.write_bytes(ALICE.to_pem_unencrypted())
    from arfsec.security.keystore import Keystore
    from arfsec.security.keyuri import did_key_from_public

    Keystore().add("alice", ALICE, passphrase=ENV["ARFSEC_PASSPHRASE"].encode())
    assert arf("sign", str(pkg), "--key", "alice", "--name", "alice/robot", "--version", "1.0.0").exit_code == 0
    assert arf("verify", str(pkg), "--trust", did_key_from_public(ALICE.public_key)).exit_code == 0
    assert arf("verify", str(pkg), "--trust", "http://127.0.0.1/alice.pem").exit_code == 1  # refused scheme


def test_wrong_passphrase_is_a_credentials_error(pkg: Path, alice: Path) -> None:
    res = arf("sign", str(pkg), "--key", "alice", "--name", "a/b", "--version", "1.0.0",
              env={"ARFSEC_PASSPHRASE": "wrong"})
    assert res.exit_code == 6 and "wrong passphrase" in res.output


def test_auth_features_set_and_check(pkg: Path, alice: Path, tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    face, voice = rng.standard_normal(256).astype(np.float32), rng.standard_normal(128).astype(np.float32)
    np.save(tmp_path / "face.npy", face)
    np.save(tmp_path / "voice.npy", voice)
    np.save(tmp_path / "stranger.npy", rng.standard_normal(256).astype(np.float32))
    assert arf("keys", "generate", "verifier", "--type", "x25519").exit_code == 0
    assert arf("keys", "generate", "other", "--type", "x25519").exit_code == 0
    assert arf("sign", str(pkg), "--key", "alice", "--name", "alice/robot", "--version", "1.0.0").exit_code == 0

    res = arf("auth-features", "set", str(pkg), "--face", str(tmp_path / "face.npy"), "--voice",
              str(tmp_path / "voice.npy"), "--recipient", "verifier")
    assert res.exit_code == 0, res.output
    assert "signature was removed" in res.output
    assert arf("verify", str(pkg), "--trust", str(alice)).exit_code == 4  # not signed any more
    assert arf("sign", str(pkg), "--key", "alice", "--name", "alice/robot", "--version", "1.0.1").exit_code == 0

    match = arf("auth-features", "check", str(pkg), "--face", str(tmp_path / "face.npy"), "--voice",
                str(tmp_path / "voice.npy"), "--key", "verifier", "--trust", str(alice), "--json")
    out = json.loads(match.stdout)
    assert match.exit_code == 0 and out["match"] and out["signatureChecked"]
    no = arf("auth-features", "check", str(pkg), "--face", str(tmp_path / "stranger.npy"), "--key", "verifier")
    assert no.exit_code == 3 and "NO MATCH" in no.stdout
    wrong_key = arf("auth-features", "check", str(pkg), "--face", str(tmp_path / "face.npy"), "--key", "other",
                    "--json")
    assert wrong_key.exit_code == 4 and json.loads(wrong_key.stdout)["error"] == "decryption_failed"
    assert arf("auth-features", "set", str(pkg), "--face", str(tmp_path / "face.npy"), "--recipient",
               "alice").exit_code == 2  # an ed25519 key cannot receive
    assert arf("auth-features", "check", str(pkg), "--key", "verifier").exit_code == 2
    for name, content in (("empty.npy", b""), ("text.npy", b"not numpy")):  # unreadable vectors: usage errors
        (tmp_path / name).write_bytes(content)
        bad = arf("auth-features", "check", str(pkg), "--face", str(tmp_path / name), "--key", "verifier")
        assert bad.exit_code == 2 and "cannot read face vector" in bad.output and "internal" not in bad.output
