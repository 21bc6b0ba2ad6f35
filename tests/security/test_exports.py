"""Contracts of the public surface (STYLE.md 6.7 and 6.10)."""

from __future__ import annotations

import re

import arfsec.errors as errors
import arfsec.security as security
from tests.conftest import ROOT


def test_security_all_is_pinned() -> None:
    assert sorted(security.__all__) == sorted([
        "ENVELOPE_PATH", "KEY_TYPES", "PAYLOAD_TYPE", "AssociationResult", "KeyResolver", "Keystore", "Manifest",
        "PrivateKey", "PublicKey", "ResolvedKey", "SetFeaturesResult", "SignResult", "TrustPolicy", "TrustStore",
        "VerificationResult", "VerifiedEntry", "arfsec_home", "check_package", "check_user_association",
        "did_key_from_public", "load_public_key", "public_from_did_key", "set_auth_features", "sign_package",
        "verify_entry", "verify_package",
        # protection (issue 6)
        "SCHEME", "ContentKey", "KeyRing", "ProtectResult", "open_protected_item", "protect_package", "read_grant",
        "select_items", "unprotect_package", "write_grant",
        # verified use (issue 10)
        "VerifiedPackage", "open_verified", "PartialResult", "extract_partial",
        # what the CLI uses (it imports the public API only; docs/architecture.md)
        "NotLicensed", "grant_info", "public_key_file", "public_key_ref", "check_new_passphrase",
        "passphrase_from_sources",
        # key release by the registry (issue 14)
        "wrap_key", "unwrap_key", "unwrap_configuration",
    ])
    for name in security.__all__:
        assert hasattr(security, name), name


def test_only_the_security_package_imports_hazmat() -> None:
    pattern = re.compile(r"^\s*(from|import)\s+cryptography\.hazmat", re.M)
    offenders = [str(p.relative_to(ROOT)) for p in (ROOT / "arfsec").rglob("*.py")
                 if pattern.search(p.read_text()) and "security" not in p.relative_to(ROOT / "arfsec").parts]
    assert offenders == []


def test_error_codes_are_unique_and_exported() -> None:
    classes = [getattr(errors, n) for n in errors.__all__ if isinstance(getattr(errors, n), type)
               and issubclass(getattr(errors, n), errors.ArfError)]
    codes = [c.code for c in classes]
    assert len(codes) == len(set(codes)), sorted(c for c in codes if codes.count(c) > 1)
    for name in ("HashMismatch", "UntrustedSigner", "DecryptionError", "KeyPinMismatch", "FetchTimeout"):
        assert name in errors.__doc__  # the tree in the docstring is kept up to date
    assert errors.UntrustedSigner.exit_code == 3 and errors.HashMismatch.exit_code == 4
    assert errors.DecryptionError.exit_code == 4 and errors.KeystoreError.exit_code == 6
