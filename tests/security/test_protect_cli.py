"""`arf protect`, `arf unprotect`, `arf grant export|show` and `arf inspect` through CliRunner."""

from __future__ import annotations

import json
import shutil
import stat
from pathlib import Path

import pytest
from click.testing import CliRunner

from arfsec.cli import app
from arfsec.package import Package
from arfsec.sample.build import SampleOptions, generate_sample
from arfsec.security.contentkeys import KeyRing
from arfsec.security.keys import PrivateKey, b64url_encode
from arfsec.security.keystore import Keystore
from tests.conftest import ROOT

KEYS = ROOT / "keys_test"
VERIFIER_PEM = KEYS / "verifier-x25519.pub.pem"
OTHER_JWK = KEYS / "other-verifier-x25519.jwk"
VERIFIER = PrivateKey.from_pem((KEYS / "verifier-x25519.key.pem").read_bytes())
OTHER = PrivateKey.from_pem((KEYS / "other-verifier-x25519.key.pem").read_bytes())
PASS = "test passphrase"
ENV = {"ARFSEC_PASSPHRASE": PASS}
runner = CliRunner()


def arf(*args: str, env: dict[str, str] | None = None, input: str | None = None):  # type: ignore[no-untyped-def]
    return runner.invoke(app, list(args), env=ENV if env is None else env, input=input, catch_exceptions=False)


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "avatar.arf"
    generate_sample(path, SampleOptions(vertices=2000))
    return path


@pytest.fixture
def pkg(built: Path, tmp_path: Path) -> Path:
    p = tmp_path / "avatar.arf"
    shutil.copyfile(built, p)
    return p


@pytest.fixture
def keystore() -> Keystore:
    """The deterministic test X25519 keys, in this test's own keystore ($ARFSEC_HOME)."""
    store = Keystore(scrypt_n=2**4)
    store.add("verifier", VERIFIER, passphrase=PASS.encode())
    store.add("other", OTHER, passphrase=PASS.encode())
    store.generate("signer", "ed25519", passphrase=PASS.encode())
    return store


def _secrets(path: Path, key: PrivateKey) -> list[str]:
    with Package.open(path) as p:
        ring = KeyRing.from_document(p.document, key)
    return [s for k in ring for s in (k.secret().hex(), b64url_encode(k.secret()))]


def test_protect_inspect_grant_unprotect(pkg: Path, tmp_path: Path, keystore: Keystore) -> None:
    out = tmp_path / "paid.arf"
    res = arf("protect", str(pkg), "--items", "lod:high_quality", "--recipient", str(VERIFIER_PEM),
              "--recipient", str(OTHER_JWK), "-o", str(out), "--json")
    assert res.exit_code == 0, res.output
    report = json.loads(res.stdout)
    assert report["ok"] and len(report["items"]) == 57 and report["removedSignature"] is False
    assert report["recipients"] == [VERIFIER.keyid, OTHER.keyid] and report["keyUri"] is None
    secrets = _secrets(out, VERIFIER)
    assert secrets and not any(s in res.output for s in secrets)  # keys are never printed

    human = arf("inspect", str(out))
    assert human.exit_code == 0
    assert "protected meshes/body.glb" in human.stdout and f"wrapped to {VERIFIER.keyid}" in human.stdout
    assert "protects meshes/body.glb" in human.stdout
    inspected = json.loads(arf("inspect", str(out), "--json").stdout)
    assert inspected["protection"][0]["recipientKeyids"] == [VERIFIER.keyid, OTHER.keyid]
    validated = arf("validate", "--strict", str(out))
    assert validated.exit_code == 0 and "57 protected items and 1 LODs need keys" in validated.stdout

    grant = tmp_path / "mine.grant"
    exported = arf("grant", "export", str(out), "--key", "verifier", "-o", str(grant), "--json")
    assert exported.exit_code == 0, exported.output
    assert len(json.loads(exported.stdout)["kids"]) == 57
    assert stat.S_IMODE(grant.stat().st_mode) == 0o600
    assert not any(s in grant.read_text() for s in secrets)
    shown = arf("grant", "show", str(grant), env={})  # no passphrase needed to list kids
    assert shown.exit_code == 0 and shown.stdout.count("kid ") == 57
    assert arf("grant", "export", str(out), "--key", "verifier", "-o", str(grant)).exit_code == 2  # exists

    clear = tmp_path / "clear.arf"
    done = arf("unprotect", str(out), "--grant", str(grant), "-o", str(clear), "--json")
    assert done.exit_code == 0, done.output
    assert clear.read_bytes() == pkg.read_bytes()
    clear2 = tmp_path / "clear2.arf"
    assert arf("unprotect", str(out), "--key", "other", "-o", str(clear2)).exit_code == 0
    assert clear2.read_bytes() == pkg.read_bytes()
    for r in (exported, shown, done):
        assert not any(s in r.output for s in secrets)


def test_protect_in_place_with_a_keystore_recipient_then_sign(pkg: Path, keystore: Keystore) -> None:
    assert arf("sign", str(pkg), "--key", "signer", "--name", "alice/robot", "--version", "1.0.0").exit_code == 0
    res = arf("protect", str(pkg), "--items", "mesh:0,textureSet:0", "--recipient", "verifier", "--group",
              "--key-uri", "https://registry.example/licence")
    assert res.exit_code == 0, res.output
    assert "under 1 content key(s)" in res.stdout and "signature covered the clear bytes" in res.output
    signed = arf("sign", str(pkg), "--key", "signer", "--name", "alice/robot", "--version", "1.0.1")
    assert signed.exit_code == 0  # protect, then sign
    with Package.open(pkg) as p:
        (config,) = p.document.structure.protectionConfigurations or []
        assert config.keyUri == "https://registry.example/licence"


def test_grant_out_keeps_keys_when_only_a_key_uri_is_given(pkg: Path, tmp_path: Path) -> None:
    grant = tmp_path / "owner.grant"
    res = arf("protect", str(pkg), "--items", "skin:0", "--key-uri", "https://registry.example/licence",
              "--grant-out", str(grant), "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["grant"] == str(grant)
    out = tmp_path / "clear.arf"
    assert arf("unprotect", str(pkg), "--grant", str(grant), "-o", str(out)).exit_code == 0
    wrong = arf("unprotect", str(pkg), "--grant", str(grant), "-o", str(out),
                env={"ARFSEC_PASSPHRASE": "not it"})
    assert wrong.exit_code == 6 and "wrong passphrase" in wrong.output


@pytest.mark.parametrize("args, code, message", [
    (["--items", "mesh:0"], 2, "at least one --recipient"),
    (["--items", "mesh:7", "--recipient", str(VERIFIER_PEM)], 2, "no mesh with id 7"),
    (["--items", "mesh:0", "--recipient", str(KEYS / "alice-ed25519.pub.pem")], 2, "X25519"),
    (["--items", "mesh:0", "--recipient", "nobody"], 6, "no key named"),
    (["--items", "mesh:0", "--recipient", "missing/key.pem"], 2, "does not exist"),
    (["--items", "mesh:0", "--recipient", str(VERIFIER_PEM), "--key-uri", "http://x.example/"], 2, "https://"),
])
def test_protect_usage_errors(pkg: Path, args: list[str], code: int, message: str) -> None:
    before = pkg.read_bytes()
    res = arf("protect", str(pkg), *args, "--json")
    assert res.exit_code == code and message in json.loads(res.stdout)["message"]
    assert pkg.read_bytes() == before


def test_not_licensed_exits_5(pkg: Path, tmp_path: Path, keystore: Keystore) -> None:
    assert arf("protect", str(pkg), "--items", "mesh:0", "--recipient", "verifier").exit_code == 0
    res = arf("unprotect", str(pkg), "--key", "other", "-o", str(tmp_path / "x.arf"), "--json")
    assert res.exit_code == 5 and json.loads(res.stdout)["error"] == "not_licensed"
    assert json.loads(res.stdout)["kid"] in json.loads(res.stdout)["message"]
    grant = arf("grant", "export", str(pkg), "--key", "other", "-o", str(tmp_path / "g.grant"))
    assert grant.exit_code == 5 and not (tmp_path / "g.grant").exists()
    both = arf("unprotect", str(pkg), "--key", "verifier", "--grant", "g", "-o", str(tmp_path / "x.arf"))
    assert both.exit_code == 2
