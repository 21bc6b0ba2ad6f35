"""Authenticity and protection: keys, package signatures, verification, encrypted biometric
features, and encrypted components with their content keys.

The only part of arfsec that imports `cryptography.hazmat`; everything else calls the verbs
re-exported here (STYLE.md 6.10). The design and the attacks each check defends against are
in `docs/security-model.md`.

Example:

    from arfsec.security import Keystore, TrustPolicy, sign_package, verify_package

    store = Keystore()
    key = store.private_key("alice", passphrase)
    sign_package("avatar.arf", key, name="alice/robot", version="1.0.0")
    manifest = verify_package("avatar.arf", policy=TrustPolicy([key.public_key]))
"""

from typing import TYPE_CHECKING

from arfsec._internal.lazy import lazy_exports

# public name -> module that defines it (imported on first use: `arf verify` must not pay for
# numpy and the protection code, PERF.md target 8)
_EXPORTS: dict[str, str] = {
    "AssociationResult": "arfsec.security.authfeatures",
    "SetFeaturesResult": "arfsec.security.authfeatures",
    "check_user_association": "arfsec.security.authfeatures",
    "set_auth_features": "arfsec.security.authfeatures",
    "ContentKey": "arfsec.security.contentkeys",
    "KeyRing": "arfsec.security.contentkeys",
    "read_grant": "arfsec.security.contentkeys",
    "write_grant": "arfsec.security.contentkeys",
    "unwrap_configuration": "arfsec.security.contentkeys",
    "unwrap_key": "arfsec.security.contentkeys",
    "wrap_key": "arfsec.security.contentkeys",
    "ENVELOPE_PATH": "arfsec.security.dsse",
    "PAYLOAD_TYPE": "arfsec.security.dsse",
    "KEY_TYPES": "arfsec.security.keys",
    "PrivateKey": "arfsec.security.keys",
    "PublicKey": "arfsec.security.keys",
    "load_public_key": "arfsec.security.keys",
    "Keystore": "arfsec.security.keystore",
    "arfsec_home": "arfsec.security.keystore",
    "KeyResolver": "arfsec.security.keyuri",
    "ResolvedKey": "arfsec.security.keyuri",
    "did_key_from_public": "arfsec.security.keyuri",
    "public_from_did_key": "arfsec.security.keyuri",
    "Manifest": "arfsec.security.manifest",
    "ProtectResult": "arfsec.security.package_protect",
    "open_protected_item": "arfsec.security.protected_read",
    "protect_package": "arfsec.security.package_protect",
    "select_items": "arfsec.security.protect_select",
    "unprotect_package": "arfsec.security.package_unprotect",
    "SCHEME": "arfsec.security.protect",
    "SignResult": "arfsec.security.sign",
    "sign_package": "arfsec.security.sign",
    "TrustPolicy": "arfsec.security.trust",
    "TrustStore": "arfsec.security.truststore",
    "VerificationResult": "arfsec.security.verify",
    "VerifiedEntry": "arfsec.security.verify",
    "check_package": "arfsec.security.verify",
    "verify_entry": "arfsec.security.verify",
    "verify_package": "arfsec.security.verify",
    "VerifiedPackage": "arfsec.security.verified",
    "open_verified": "arfsec.security.verified",
    "PartialResult": "arfsec.security.partial",
    "extract_partial": "arfsec.security.partial",
}

# Names the CLI needs (it imports only public API; docs/architecture.md "Public API").
_EXPORTS.update({
    "NotLicensed": "arfsec.security.contentkeys",
    "grant_info": "arfsec.security.contentkeys",
    "public_key_file": "arfsec.security.keyref",
    "public_key_ref": "arfsec.security.keyref",
    "check_new_passphrase": "arfsec.security.keystore",
    "passphrase_from_sources": "arfsec.security.keystore",
})

__all__ = [
    "ENVELOPE_PATH",
    "KEY_TYPES",
    "PAYLOAD_TYPE",
    "SCHEME",
    "AssociationResult",
    "ContentKey",
    "KeyResolver",
    "KeyRing",
    "Keystore",
    "Manifest",
    # the CLI's (see the _EXPORTS.update above)
    "NotLicensed",
    "PartialResult",
    "PrivateKey",
    "ProtectResult",
    "PublicKey",
    "ResolvedKey",
    "SetFeaturesResult",
    "SignResult",
    "TrustPolicy",
    "TrustStore",
    "VerificationResult",
    "VerifiedEntry",
    "VerifiedPackage",
    "arfsec_home",
    "check_new_passphrase",
    "check_package",
    "check_user_association",
    "did_key_from_public",
    "extract_partial",
    "grant_info",
    "load_public_key",
    "open_protected_item",
    "open_verified",
    "passphrase_from_sources",
    "protect_package",
    "public_from_did_key",
    "public_key_file",
    "public_key_ref",
    "read_grant",
    "select_items",
    "set_auth_features",
    "sign_package",
    "unprotect_package",
    "unwrap_configuration",
    "unwrap_key",
    "verify_entry",
    "verify_package",
    "wrap_key",
    "write_grant",
]


__getattr__, __dir__ = lazy_exports(__name__, globals(), _EXPORTS)


if TYPE_CHECKING:
    from arfsec.security.authfeatures import (
        AssociationResult,
        SetFeaturesResult,
        check_user_association,
        set_auth_features,
    )
    from arfsec.security.contentkeys import (
        ContentKey,
        KeyRing,
        NotLicensed,
        grant_info,
        read_grant,
        unwrap_configuration,
        unwrap_key,
        wrap_key,
        write_grant,
    )
    from arfsec.security.dsse import ENVELOPE_PATH, PAYLOAD_TYPE
    from arfsec.security.keyref import public_key_file, public_key_ref
    from arfsec.security.keys import KEY_TYPES, PrivateKey, PublicKey, load_public_key
    from arfsec.security.keystore import Keystore, arfsec_home, check_new_passphrase, passphrase_from_sources
    from arfsec.security.keyuri import KeyResolver, ResolvedKey, did_key_from_public, public_from_did_key
    from arfsec.security.manifest import Manifest
    from arfsec.security.package_protect import ProtectResult, protect_package
    from arfsec.security.package_unprotect import unprotect_package
    from arfsec.security.partial import PartialResult, extract_partial
    from arfsec.security.protect import SCHEME
    from arfsec.security.protect_select import select_items
    from arfsec.security.protected_read import open_protected_item
    from arfsec.security.sign import SignResult, sign_package
    from arfsec.security.trust import TrustPolicy
    from arfsec.security.truststore import TrustStore
    from arfsec.security.verified import VerifiedPackage, open_verified
    from arfsec.security.verify import (
        VerificationResult,
        VerifiedEntry,
        check_package,
        verify_entry,
        verify_package,
    )
