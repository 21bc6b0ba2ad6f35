"""The keystore: ARFSEC_HOME, encryption at rest, file modes, atomic writes, passphrase sources."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest

from arfsec.errors import BadPassphrase, KeyExists, KeyNotFound, KeystoreError, UsageError
from arfsec.security.keys import b64url_encode
from arfsec.security.keystore import Keystore, arfsec_home, passphrase_from_sources

PW = b"correct horse battery staple"


@pytest.fixture
def store(_isolated_home: Path) -> Keystore:
    return Keystore(scrypt_n=2**10)  # fast for tests; files record their own cost


def test_arfsec_home_moves_everything(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ARFSEC_HOME", str(tmp_path / "h"))
    assert arfsec_home() == tmp_path / "h"
    assert Keystore().directory == tmp_path / "h" / "keys"
    assert arfsec_home({}) == Path.home() / ".arfsec"


@pytest.mark.parametrize("key_type", ["ed25519", "p256", "x25519"])
def test_generate_unlock_and_modes(store: Keystore, key_type: str) -> None:
    info = store.generate("k1", key_type, passphrase=PW)
    path = store.directory / "k1.key.json"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert stat.S_IMODE(store.directory.stat().st_mode) == 0o700
    key = store.private_key("k1", PW)
    assert key.public_key == info.public_key == store.public_key("k1")
    # Encrypted at rest: the private bytes appear nowhere in the file, in any encoding.
    secret = key.private_bytes_raw()
    text = path.read_bytes()
    assert secret not in text and b64url_encode(secret).encode() not in text and secret.hex().encode() not in text
    assert [i.name for i in store.list()] == ["k1"]
    assert not [p for p in store.directory.iterdir() if p.name.endswith(".tmp")]


def test_wrong_passphrase_and_tampering_are_bad_passphrase(store: Keystore) -> None:
    store.generate("k", passphrase=PW)
    with pytest.raises(BadPassphrase):
        store.private_key("k", b"wrong")
    path = store.directory / "k.key.json"
    record = json.loads(path.read_bytes())
    other = Keystore(store.home, scrypt_n=2**10)
    other.generate("k2", passphrase=PW)
    record["public"] = json.loads((store.directory / "k2.key.json").read_bytes())["public"]
    record["keyid"] = other.info("k2").keyid
    path.write_text(json.dumps(record))
    path.chmod(0o600)
    with pytest.raises(BadPassphrase):  # AAD binds the public key: swapped halves fail
        store.private_key("k", PW)


def test_group_readable_key_file_is_refused(store: Keystore) -> None:
    store.generate("k", passphrase=PW)
    (store.directory / "k.key.json").chmod(0o644)
    with pytest.raises(KeystoreError, match="readable by other users"):
        store.private_key("k", PW)


def test_names_existing_missing_and_empty_passphrase(store: Keystore) -> None:
    store.generate("alice", passphrase=PW)
    with pytest.raises(KeyExists):
        store.generate("alice", passphrase=PW)
    with pytest.raises(KeyNotFound):
        store.private_key("bob", PW)
    for bad in ("../evil", "a/b", "", ".hidden", "x" * 65):
        with pytest.raises(UsageError, match="invalid key name"):
            store.generate(bad, passphrase=PW)
    with pytest.raises(KeystoreError, match="empty passphrase"):
        store.generate("new", passphrase=b"")
    with pytest.raises(UsageError, match="unknown key type"):
        store.generate("new", "rsa", passphrase=PW)
    assert not (store.home.parent / "evil.key.json").exists()


def test_failed_write_leaves_nothing(store: Keystore, monkeypatch: pytest.MonkeyPatch) -> None:
    store.generate("first", passphrase=PW)

    def boom(*_a: object, **_k: object) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    monkeypatch.setattr(Path, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        store.generate("second", passphrase=PW)
    assert sorted(p.name for p in store.directory.iterdir()) == ["first.key.json"]


def test_passphrase_sources(tmp_path: Path) -> None:
    f = tmp_path / "pw"
    f.write_bytes(b"from file\n")
    assert passphrase_from_sources(f, {"ARFSEC_PASSPHRASE": "env"}) == b"from file"
    assert passphrase_from_sources(None, {"ARFSEC_PASSPHRASE": "env"}) == b"env"
    assert passphrase_from_sources(None, {}) is None
    with pytest.raises(KeystoreError, match="empty"):
        passphrase_from_sources(None, {"ARFSEC_PASSPHRASE": ""})
    with pytest.raises(KeystoreError):
        passphrase_from_sources(tmp_path / "missing", {})


def test_corrupt_key_file_is_reported(store: Keystore) -> None:
    store.directory.mkdir(parents=True)
    (store.directory / "bad.key.json").write_text('{"_type": "arfsec/key/v1", "_type": 1}')
    with pytest.raises(KeystoreError, match="not valid JSON"):
        store.list()
