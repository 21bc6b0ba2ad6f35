"""The trust store: the public keys a verifier trusts, one file each, in one directory.

`$ARFSEC_HOME/trust` by default (`arf trust add|list|remove`; `arf verify` reads it when no
`--trust` is given). A trust anchor anyone else can change is no anchor, so before any key
is read:

1. the directory must not be writable by group or others (else anyone may add a file);
2. no key file may be writable by group or others (else anyone may swap a key);
3. every file with a key suffix must hold exactly one public key (a half-read store is
   worse than a refusal).

A refusal is `TrustStoreError`, naming the path and the `chmod` that fixes it. Files are
written atomically, mode 0644, in a 0700 directory created on first use.

Example:

    store = TrustStore()                     # $ARFSEC_HOME/trust
    store.add(PublicKey.from_pem(pem), name="alice")
    policy = store.policy(threshold=1)
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from arfsec._internal.atomic import atomic_write
from arfsec.errors import ArfError, KeyExists, KeyNotFound, TrustStoreError, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.security.keys import PublicKey, load_public_key
from arfsec.security.trust import TRUST_STORE_SUFFIXES, TrustPolicy, check_not_writable_by_others

__all__ = ["TrustEntry", "TrustStore"]

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")


@dataclass(frozen=True)
class TrustEntry:
    """One trusted key and the file it came from."""

    name: str
    path: Path
    key: PublicKey

    def to_dict(self) -> dict[str, str]:
        return {"name": self.name, "path": str(self.path), "type": self.key.type, "keyid": self.key.keyid}


class TrustStore:
    """The trust store directory (`home/trust`, default `$ARFSEC_HOME/trust`)."""

    def __init__(self, directory: Path | None = None, *, limits: Limits = DEFAULT_LIMITS) -> None:
        if directory is None:
            from arfsec.security.keystore import arfsec_home

            directory = arfsec_home() / "trust"
        self.directory = Path(directory)
        self._limits = limits

    def entries(self) -> list[TrustEntry]:
        """Every trusted key, sorted by file name, after the mode checks (module docstring)."""
        if not self.directory.exists():
            return []
        if not self.directory.is_dir():
            raise UsageError(f"trust store {self.directory} is not a directory")
        check_not_writable_by_others(self.directory, "trust store")
        out = []
        for path in sorted(self.directory.iterdir()):
            if path.suffix not in TRUST_STORE_SUFFIXES or not path.is_file():
                continue
            check_not_writable_by_others(path, "trust store file")
            try:
                with path.open("rb") as f:
                    key = load_public_key(f.read(self._limits.max_key_size + 1), limits=self._limits)
            except ArfError as e:
                raise TrustStoreError(f"trust store file {path} is not a public key: {e.message}; remove it "
                                      f"(arf trust remove {path.stem})", path=str(path)) from None
            out.append(TrustEntry(path.stem, path, key))
        return out

    def policy(self, *, threshold: int = 1, extra: Iterable[PublicKey] = ()) -> TrustPolicy:
        return TrustPolicy([*extra, *(e.key for e in self.entries())], threshold)

    def add(self, key: PublicKey, *, name: str | None = None) -> TrustEntry:
        """Trust `key`, stored as `NAME.pem` (default: its type and the first 16 hex of its key id)."""
        name = name or f"{key.type}-{key.keyid[:16]}"
        if not _NAME.fullmatch(name):
            raise UsageError(f"invalid trust name {name!r}: use letters, digits, '.', '_' or '-'")
        for e in self.entries():
            if e.key.keyid == key.keyid:
                raise KeyExists(f"key {key.keyid} is already trusted, as {e.name!r} ({e.path})")
            if e.name == name:
                raise KeyExists(f"a trusted key named {name!r} already exists ({e.path}); choose another --name")
        if not self.directory.exists():
            self.directory.mkdir(mode=0o700, parents=True)
            self.directory.chmod(0o700)
        path = self.directory / f"{name}.pem"
        with atomic_write(path, mode=0o644) as f:
            f.write(key.to_pem())
        return TrustEntry(name, path, key)

    def remove(self, name_or_keyid: str) -> TrustEntry:
        """Stop trusting a key, named by its trust name or key id (or a unique key id prefix of 8+)."""
        entries = self.entries()
        found = [e for e in entries if e.name == name_or_keyid] or [
            e for e in entries if len(name_or_keyid) >= 8 and e.key.keyid.startswith(name_or_keyid)]
        if not found:
            raise KeyNotFound(f"no trusted key named {name_or_keyid!r} in {self.directory} "
                              "(`arf trust list` shows them)")
        if len(found) > 1:
            raise UsageError(f"{name_or_keyid!r} matches {len(found)} trusted keys; give the full name")
        found[0].path.unlink()
        return found[0]
