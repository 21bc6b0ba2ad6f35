"""Logins under ARFSEC_HOME: the token sealed at rest (the keystore's scrypt + AES-GCM grant code),
bound to its registry, and forgotten on logout."""

from __future__ import annotations

import shutil
import stat
from pathlib import Path

import pytest

from arfsec.client.credentials import Login, LoginStore, registry_dir_name
from arfsec.errors import BadPassphrase, DecryptionError, NotLoggedIn, UsageError

TOKEN = "arfreg_abcdefghijklmnopqrstuvwxyz0123456789"


def _login(store: LoginStore, url: str) -> Login:
    d = store.path_for(url)
    (d / "tuf").mkdir(parents=True)
    return Login(url, url + "tuf/metadata/", url + "tuf/targets/", "alice", "0" * 64, d)


def test_the_token_is_sealed_and_only_the_passphrase_opens_it(tmp_path: Path) -> None:
    store = LoginStore(tmp_path, scrypt_n=2**10)
    login = _login(store, "http://127.0.0.1:8470/")
    store.save(login, TOKEN, b"right")
    for p in tmp_path.rglob("*"):
        if p.is_file():
            assert TOKEN.encode() not in p.read_bytes(), p
            if p.name.startswith("token"):
                assert stat.S_IMODE(p.stat().st_mode) == 0o600
    loaded = store.load()  # the default registry
    assert loaded == login
    assert store.token(loaded, b"right") == TOKEN
    with pytest.raises(BadPassphrase):
        store.token(loaded, b"wrong")


def test_a_token_file_copied_to_another_registry_does_not_open(tmp_path: Path) -> None:
    store = LoginStore(tmp_path, scrypt_n=2**10)
    a = _login(store, "http://127.0.0.1:8470/")
    b = _login(store, "http://127.0.0.1:9999/")
    store.save(a, TOKEN, b"pw")
    store.save(b, "other-token", b"pw")
    before = (b.directory / "token.bin").read_bytes()
    shutil.copyfile(a.directory / "token.bin", b.directory / "token.bin")
    shutil.copyfile(a.directory / "token.grant.json", b.directory / "token.grant.json")
    with pytest.raises(DecryptionError):
        store.token(b, b"pw")  # the ciphertext is bound to registry A's URL
    assert before != (b.directory / "token.bin").read_bytes()


def test_logout_forgets_the_registry(tmp_path: Path) -> None:
    store = LoginStore(tmp_path, scrypt_n=2**10)
    login = _login(store, "http://127.0.0.1:8470/")
    store.save(login, TOKEN, b"pw")
    store.remove()
    assert not login.directory.exists()
    with pytest.raises(NotLoggedIn):
        store.load()
    with pytest.raises(NotLoggedIn):
        store.load("http://127.0.0.1:8470/")


@pytest.mark.parametrize("token", ["", "two\nlines", "x" * 9000, "nul\x00"])
def test_unusable_tokens_are_refused_before_anything_is_written(tmp_path: Path, token: str) -> None:
    store = LoginStore(tmp_path, scrypt_n=2**10)
    login = _login(store, "http://127.0.0.1:8470/")
    with pytest.raises(UsageError):
        store.save(login, token, b"pw")
    assert not (login.directory / "token.bin").exists()


def test_directory_names_are_host_and_port() -> None:
    assert registry_dir_name("http://127.0.0.1:8470/") == "127.0.0.1_8470"
    assert registry_dir_name("https://Registry.Example/") == "registry.example_443"
    with pytest.raises(UsageError):
        registry_dir_name("http:///nohost")
