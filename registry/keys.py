"""The repository's keys: TUF root (one or more, threshold-capable, may be kept offline),
targets, bins (the succinct delegation), snapshot, timestamp, and the package countersigning key.

All are Ed25519, stored as unencrypted PKCS#8 PEM files (mode 0600) in `DATA/keys/` (0700),
except root keys written elsewhere with `arf registry init --root-key-out DIR`: the server
never needs them (root is signed once at init; rotation is an offline step). The online keys
must be readable by every server process of one registry (docs/registry.md, "Operations").
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from securesystemslib.signer import CryptoSigner, SSlibKey

from arfsec.security import PrivateKey
from registry._fs import write_durable

__all__ = ["ONLINE_ROLES", "RepoKeys", "generate_keys", "load_signer"]

ONLINE_ROLES = ("targets", "bins", "snapshot", "timestamp")


def _signer(private: Ed25519PrivateKey) -> CryptoSigner:
    return CryptoSigner(private, SSlibKey.from_crypto(private.public_key()))


def load_signer(path: Path) -> CryptoSigner:
    private = serialization.load_pem_private_key(path.read_bytes(), password=None)
    if not isinstance(private, Ed25519PrivateKey):
        raise ValueError(f"{path} is not an Ed25519 private key")
    return _signer(private)


def _write_private(path: Path, private: Ed25519PrivateKey) -> None:
    pem = private.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                serialization.NoEncryption())
    write_durable(path, pem, mode=0o600)


@dataclass
class RepoKeys:
    root: list[CryptoSigner]  # empty on a server whose root keys are offline
    online: dict[str, CryptoSigner]
    countersign: PrivateKey
    # X25519: publishers wrap content keys to it (`arf protect --registry`); the key-release
    # endpoint unwraps them and re-wraps to an entitled requester (registry.keyrelease)
    keyrelease: PrivateKey | None = None

    @classmethod
    def load(cls, keys_dir: Path) -> RepoKeys:
        if not keys_dir.is_dir():
            raise FileNotFoundError(f"{keys_dir} does not exist: run `arf registry init --data DIR` first")
        root = [load_signer(p) for p in sorted(keys_dir.glob("root-*.pem"))]
        online = {role: load_signer(keys_dir / f"{role}.pem") for role in ONLINE_ROLES}
        countersign = PrivateKey.from_pem((keys_dir / "countersign.pem").read_bytes())
        release = keys_dir / "keyrelease.pem"
        keyrelease = PrivateKey.from_pem(release.read_bytes()) if release.exists() else None
        return cls(root, online, countersign, keyrelease)

    def ensure_keyrelease(self, keys_dir: Path) -> PrivateKey:
        """The key-release key, made the first time (a registry initialised before it existed)."""
        if self.keyrelease is None:
            path = keys_dir / "keyrelease.pem"
            if not path.exists():
                write_durable(path, PrivateKey.generate("x25519").to_pem_unencrypted(), mode=0o600)
            self.keyrelease = PrivateKey.from_pem(path.read_bytes())
        return self.keyrelease


def generate_keys(keys_dir: Path, *, root_keys: int, root_out: Path | None) -> RepoKeys:
    """New keys for a new repository; root private keys go to `root_out` when given."""
    keys_dir.mkdir(parents=True, mode=0o700, exist_ok=False)
    keys_dir.chmod(0o700)
    root_dir = root_out or keys_dir
    root_dir.mkdir(parents=True, mode=0o700, exist_ok=True)
    root: list[CryptoSigner] = []
    for i in range(1, root_keys + 1):
        private = Ed25519PrivateKey.generate()
        _write_private(root_dir / f"root-{i}.pem", private)
        root.append(_signer(private))
    online: dict[str, CryptoSigner] = {}
    for role in ONLINE_ROLES:
        private = Ed25519PrivateKey.generate()
        _write_private(keys_dir / f"{role}.pem", private)
        online[role] = _signer(private)
    countersign = PrivateKey.generate("ed25519")
    write_durable(keys_dir / "countersign.pem", countersign.to_pem_unencrypted(), mode=0o600)
    keyrelease = PrivateKey.generate("x25519")
    write_durable(keys_dir / "keyrelease.pem", keyrelease.to_pem_unencrypted(), mode=0o600)
    return RepoKeys(root, online, countersign, keyrelease)
