"""Everyday key handling from the CLI: passphrases without a terminal, three tries at one,
`keys import|delete|passwd`, and `trust add|list|remove` over a trust store others cannot write."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from arfsec.cli import app
from arfsec.security import Keystore

runner = CliRunner()
PASS = "correct horse battery"
KEYS = Path(__file__).resolve().parents[2] / "keys_test"


def arf(*args: str, input: str | None = None, env: dict[str, str] | None = None):  # type: ignore[no-untyped-def]
    return runner.invoke(app, list(args), input=input, env=env or {})


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture
def home() -> Path:
    return Path(os.environ["ARFSEC_HOME"])


@pytest.fixture
def alice(home: Path) -> str:
    assert arf("keys", "generate", "alice", env={"ARFSEC_PASSPHRASE": PASS}).exit_code == 0
    return "alice"


@pytest.fixture
def tty(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("arfsec.cli._secrets._interactive", lambda: True)


@pytest.mark.parametrize("args", [
    ["keys", "generate", "bob"],
    ["sign", "{pkg}", "--key", "alice", "--name", "a/b", "--version", "1.0.0"],
    ["keys", "passwd", "alice"],
    ["unprotect", "{pkg}", "--grant", "{pkg}", "-o", "{tmp}/out.arf"],
])
def test_no_passphrase_and_no_terminal_fails_at_once_naming_both(args: list[str], alice: str, small_sample: Path,
                                                                 tmp_path: Path, home: Path) -> None:
    pkg = tmp_path / "a.arf"
    shutil.copy(small_sample, pkg)
    before = _snapshot(tmp_path), _snapshot(home)
    filled = [a.format(pkg=pkg, tmp=tmp_path) for a in args]
    res = arf(*filled)
    assert res.exit_code == 6, res.output
    assert "--passphrase-file" in res.stderr and "ARFSEC_PASSPHRASE" in res.stderr
    assert "Traceback" not in res.output and len(res.stderr.strip().splitlines()) == 1
    assert json.loads(arf(*filled, "--json").stdout)["error"] == "passphrase_required"
    assert (_snapshot(tmp_path), _snapshot(home)) == before


def test_three_tries_at_a_terminal_and_the_prompt_names_the_key(alice: str, small_sample: Path, tmp_path: Path,
                                                                tty: None) -> None:
    pkg = tmp_path / "a.arf"
    shutil.copy(small_sample, pkg)
    sign = ("sign", str(pkg), "--key", "alice", "--name", "a/b", "--version", "1.0.0")
    res = arf(*sign, input=f"wrong one\nwrong two\n{PASS}\n")
    assert res.exit_code == 0, res.output
    assert "Passphrase for key 'alice'" in res.stderr and "2 tries left" in res.stderr and "1 try left" in res.stderr
    before = pkg.read_bytes()
    res = arf(*sign, "--replace", input="a\nb\nc\n")
    assert res.exit_code == 6 and "wrong passphrase" in res.stderr
    assert pkg.read_bytes() == before


def test_a_wrong_passphrase_from_a_file_fails_without_retrying(alice: str, small_sample: Path, tmp_path: Path) -> None:
    secret = tmp_path / "pw"
    secret.write_text("not the passphrase\n")
    res = arf("sign", str(small_sample), "--key", "alice", "--passphrase-file", str(secret), "-o",
              str(tmp_path / "s.arf"), "--name", "a/b", "--version", "1.0.0")
    assert res.exit_code == 6 and "wrong passphrase" in res.stderr
    assert not (tmp_path / "s.arf").exists()


def test_short_passphrase_refused_at_generation(home: Path, tty: None, tmp_path: Path) -> None:
    res = arf("keys", "generate", "bob", env={"ARFSEC_PASSPHRASE": "short"})
    assert res.exit_code == 6 and "at least 8" in res.stderr
    res = arf("keys", "generate", "bob", input="seven77\nseven77\n")
    assert res.exit_code == 6 and "at least 8" in res.stderr
    assert not (home / "keys" / "bob.key.json").exists()


def test_passphrase_file_over_its_limit_is_refused_not_truncated(home: Path, tmp_path: Path) -> None:
    secret = tmp_path / "pw"
    secret.write_bytes(b"x" * 4097)
    res = arf("keys", "generate", "bob", "--passphrase-file", str(secret), "--json")
    report = json.loads(res.stdout)
    assert res.exit_code == 1 and report["error"] == "limit_exceeded" and report["limit"] == "max_passphrase_file"
    assert not (home / "keys").exists()


def test_generate_says_where_the_key_is_and_how_to_export_it(home: Path) -> None:
    res = arf("keys", "generate", "carol", env={"ARFSEC_PASSPHRASE": PASS})
    assert res.exit_code == 0
    assert str(home / "keys" / "carol.key.json") in res.stdout
    assert "arf keys export carol > carol.pub.pem" in res.stdout


def test_keys_import_delete_passwd(home: Path, tmp_path: Path) -> None:
    env = {"ARFSEC_PASSPHRASE": PASS}
    res = arf("keys", "import", "al", str(KEYS / "alice-ed25519.key.pem"), "--json", env=env)
    assert res.exit_code == 0, res.output
    from keys_test.generate import test_key

    assert json.loads(res.stdout)["keyid"] == test_key("alice-ed25519").public_key.keyid
    assert arf("keys", "import", "al2", str(KEYS / "alice-ed25519.pub.pem"), env=env).exit_code == 1

    new = tmp_path / "new"
    new.write_text("a brand new passphrase\n")
    old = tmp_path / "old"
    old.write_text(PASS)
    assert arf("keys", "passwd", "al", "--passphrase-file", str(old), "--new-passphrase-file", str(new)).exit_code == 0
    store = Keystore()
    assert store.private_key("al", b"a brand new passphrase").keyid == test_key("alice-ed25519").keyid
    short = tmp_path / "short"
    short.write_text("tiny")
    res = arf("keys", "passwd", "al", "--passphrase-file", str(new), "--new-passphrase-file", str(short))
    assert res.exit_code == 6 and "at least 8" in res.stderr
    assert store.private_key("al", b"a brand new passphrase")  # unchanged

    refused = arf("keys", "delete", "al")
    assert refused.exit_code == 2 and "--yes" in refused.stderr and store.exists("al")
    assert arf("keys", "delete", "al", "--yes").exit_code == 0 and not store.exists("al")
    assert arf("keys", "delete", "al", "--yes").exit_code == 6  # unknown key


def test_trust_add_list_remove_and_verify_uses_it(alice: str, small_sample: Path, tmp_path: Path,
                                                  home: Path) -> None:
    pkg = tmp_path / "a.arf"
    assert arf("sign", str(small_sample), "--key", "alice", "-o", str(pkg), "--name", "a/b", "--version", "1.0.0",
               env={"ARFSEC_PASSPHRASE": PASS}).exit_code == 0
    untrusted = arf("verify", str(pkg))
    assert untrusted.exit_code == 3
    assert str(home / "trust") in untrusted.stdout and "arf trust add" in untrusted.stdout
    assert json.loads(arf("verify", str(pkg), "--json").stdout)["trustSources"] == [
        f"the trust store {home / 'trust'}"]

    pub = tmp_path / "alice.pub.pem"
    pub.write_text(arf("keys", "export", "alice").stdout)
    added = arf("trust", "add", str(pub), "--name", "alice", "--json")
    assert added.exit_code == 0 and json.loads(added.stdout)["name"] == "alice"
    assert arf("trust", "add", str(pub)).exit_code == 2  # already trusted
    listed = json.loads(arf("trust", "list", "--json").stdout)
    assert [k["name"] for k in listed["keys"]] == ["alice"]
    assert arf("verify", str(pkg)).exit_code == 0

    assert arf("trust", "remove", "alice").exit_code == 0
    assert arf("verify", str(pkg)).exit_code == 3
    assert arf("trust", "remove", "alice").exit_code == 6


@pytest.mark.parametrize("target", ["file", "directory"])
def test_a_trust_store_others_can_write_is_refused_with_the_fix(target: str, alice: str, tmp_path: Path,
                                                                home: Path) -> None:
    pub = tmp_path / "alice.pub.pem"
    pub.write_text(arf("keys", "export", "alice").stdout)
    assert arf("trust", "add", str(pub), "--name", "alice").exit_code == 0
    path = home / "trust" / "alice.pem" if target == "file" else home / "trust"
    path.chmod(path.stat().st_mode | 0o002)
    for args in (("trust", "list"), ("verify", str(pub))):
        res = arf(*args)
        assert res.exit_code == 2 and f"chmod go-w {path}" in res.stderr, res.output
    # and from the library, for --trust-store too
    from arfsec.errors import TrustStoreError
    from arfsec.security import TrustPolicy

    with pytest.raises(TrustStoreError, match="writable by others"):
        TrustPolicy.from_directory(home / "trust")
