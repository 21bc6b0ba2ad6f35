"""Who the verifier trusts: a set of public keys and a threshold ("at least N of these keys").

A signature is *valid* when it verifies; it is *trusted* only when its key is in this set. Keys
enter the set from a trust store directory (`$ARFSEC_HOME/trust` by default: one PEM or JWK
public key per file), from files named on the command line, or from key URIs resolved and
pinned by `KeyResolver`. Holding a key in the keystore does not make it trusted.

Example:

    policy = TrustPolicy([alice, registry], threshold=2)   # both must have signed
    policy = TrustPolicy.from_directory(Path("~/.arfsec/trust").expanduser())
"""

from __future__ import annotations

import stat
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from arfsec.errors import ArfError, TrustStoreError, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.security.keys import PublicKey, load_public_key

__all__ = ["TRUST_STORE_SUFFIXES", "TrustPolicy", "check_not_writable_by_others"]

TRUST_STORE_SUFFIXES = (".pem", ".jwk", ".pub", ".json")


def check_not_writable_by_others(path: Path, what: str) -> None:
    """Refuse `path` when its group or others may write it: they could change whom you trust."""
    mode = path.stat().st_mode
    if mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise TrustStoreError(f"{what} {path} is writable by others (mode {stat.S_IMODE(mode):o}), so anyone could "
                              f"change whom you trust: run `chmod go-w {path}`, then check its keys", path=str(path))


@dataclass(frozen=True, init=False)
class TrustPolicy:
    """Trusted keys by key id, and how many distinct ones must have signed.

    Raises `ValueError` for a threshold below 1 (a policy that passes vacuously is a bug,
    as sigstore's `AllOf([])` refuses) or above the number of keys (it could never pass).
    A policy with no keys at all is allowed: nothing is trusted, validity is still reported.
    """

    keys: dict[str, PublicKey]
    threshold: int

    def __init__(self, keys: Iterable[PublicKey] = (), threshold: int = 1) -> None:
        by_id = {k.keyid: k for k in keys}
        if threshold < 1:
            raise ValueError("threshold must be at least 1")
        if by_id and threshold > len(by_id):
            raise ValueError(f"threshold {threshold} exceeds the {len(by_id)} trusted key(s)")
        object.__setattr__(self, "keys", by_id)
        object.__setattr__(self, "threshold", threshold)

    @classmethod
    def from_directory(cls, directory: Path, *, threshold: int = 1, extra: Iterable[PublicKey] = (),
                       limits: Limits = DEFAULT_LIMITS) -> TrustPolicy:
        """Every public key file in `directory` (suffixes `TRUST_STORE_SUFFIXES`), plus `extra`.

        Raises `UsageError` when the directory is missing or a file is not a public key: a
        trust store that is silently half-read is worse than one that refuses. Raises
        `TrustStoreError` when the directory or a key file is writable by group or others.
        """
        if not directory.is_dir():
            raise UsageError(f"trust store {directory} is not a directory")
        check_not_writable_by_others(directory, "trust store")
        keys = list(extra)
        for path in sorted(directory.iterdir()):
            if path.suffix not in TRUST_STORE_SUFFIXES or not path.is_file():
                continue
            check_not_writable_by_others(path, "trust store file")
            try:
                keys.append(load_public_key(path.read_bytes()[: limits.max_key_size + 1], limits=limits))
            except ArfError as e:
                raise UsageError(f"trust store file {path} is not a public key: {e.message}") from None
        return cls(keys, threshold)

    def key(self, keyid: str) -> PublicKey | None:
        return self.keys.get(keyid)

    def is_trusted(self, keyid: str) -> bool:
        return keyid in self.keys
