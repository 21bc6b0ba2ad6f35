"""One sealed-record helper for key files and grant files (scrypt + AES-256-GCM)."""

from __future__ import annotations

from pathlib import Path

import pytest

from arfsec.errors import BadPassphrase, KeystoreError
from arfsec.security.sealed import open_sealed, seal

BAD = BadPassphrase("wrong passphrase or altered")


def test_round_trip_and_binding() -> None:
    record = seal(b"secret bytes", b"a passphrase", b"aad-1", scrypt_n=2**4)
    assert set(record) == {"kdf", "aead", "nonce", "ct"}
    assert bytes(open_sealed(record, b"a passphrase", b"aad-1", what="x", bad=BAD)) == b"secret bytes"
    with pytest.raises(BadPassphrase):
        open_sealed(record, b"another one", b"aad-1", what="x", bad=BAD)
    with pytest.raises(BadPassphrase):  # the clear members it is bound to cannot be swapped
        open_sealed(record, b"a passphrase", b"aad-2", what="x", bad=BAD)


def test_a_planted_record_cannot_ask_for_gigabytes() -> None:
    record = seal(b"s", b"a passphrase", b"", scrypt_n=2**4)
    record["kdf"]["n"] = 2**22
    with pytest.raises(KeystoreError, match="scrypt parameters out of range"):
        open_sealed(record, b"a passphrase", b"", what="key file k", bad=BAD)


def test_key_and_grant_files_seal_through_it_only() -> None:
    security = Path(__file__).resolve().parents[2] / "arfsec" / "security"
    for name in ("keystore.py", "contentkeys.py"):
        text = (security / name).read_text()
        assert "Scrypt" not in text and "from arfsec.security.sealed import" in text, name
