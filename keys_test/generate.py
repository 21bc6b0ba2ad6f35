"""Write the deterministic test-only keys of this directory from fixed seeds.

NEVER TRUST THESE KEYS. The seeds are in this file, so anyone can recreate the private keys:
they exist so that tests, docs and demos have stable key ids and reproducible signatures.

    python keys_test/generate.py           # (re)write the files
    python keys_test/generate.py --check   # exit 1 if a file differs from what the seeds give
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from arfsec.security.keys import PrivateKey

HERE = Path(__file__).resolve().parent

#: name -> (key type, seed). Seeds are public on purpose.
TEST_KEYS: dict[str, tuple[str, bytes]] = {
    "alice-ed25519": ("ed25519", b"arfsec keys_test alice"),
    "bob-p256": ("p256", b"arfsec keys_test bob"),
    "mallory-ed25519": ("ed25519", b"arfsec keys_test mallory"),
    "registry-ed25519": ("ed25519", b"arfsec keys_test registry"),
    "verifier-x25519": ("x25519", b"arfsec keys_test verifier"),
    "other-verifier-x25519": ("x25519", b"arfsec keys_test other verifier"),
}


def test_key(name: str) -> PrivateKey:
    """The private key `name` (see TEST_KEYS), derived from its public seed."""
    key_type, seed = TEST_KEYS[name]
    return PrivateKey.from_seed(key_type, seed)


def files() -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    for name in TEST_KEYS:
        key = test_key(name)
        out[f"{name}.key.pem"] = key.to_pem_unencrypted()
        out[f"{name}.pub.pem"] = key.public_key.to_pem()
        out[f"{name}.jwk"] = (json.dumps(key.public_key.to_jwk(), indent=2) + "\n").encode()
    return out


def main(argv: list[str]) -> int:
    wanted = files()
    if "--check" in argv:
        bad = [n for n, data in wanted.items() if not (HERE / n).is_file() or (HERE / n).read_bytes() != data]
        for n in bad:
            print(f"keys_test/{n} differs from its seed", file=sys.stderr)
        return 1 if bad else 0
    for n, data in wanted.items():
        (HERE / n).write_bytes(data)
    print(f"wrote {len(wanted)} files in {HERE}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
