"""Shared tools for the security tests: test keys, a package factory, attacker rewrites and the
"nothing changed" check (SECURITY.md section 11)."""

from __future__ import annotations

import base64
import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

from arfsec.container import ZipReader, ZipWriter, canonical_order
from arfsec.security.dsse import ENVELOPE_PATH, PAYLOAD_TYPE, Envelope, Signature, pae
from arfsec.security.keys import PrivateKey
from keys_test.generate import test_key
from tests.model import factory

ALICE = test_key("alice-ed25519")
BOB = test_key("bob-p256")
MALLORY = test_key("mallory-ed25519")
REGISTRY = test_key("registry-ed25519")
VERIFIER = test_key("verifier-x25519")
OTHER_VERIFIER = test_key("other-verifier-x25519")


def minimal_entries(extra: dict[str, bytes] | None = None, *, avatar_id: str | None = None) -> dict[str, bytes]:
    """A small valid package: the model factory's document and a few bytes per data item."""
    doc = factory.document()
    if avatar_id is not None:
        doc["metadata"]["id"] = avatar_id
    entries = {"arf.json": (json.dumps(doc, indent=2) + "\n").encode()}
    for i, item in enumerate(doc["data"]):
        entries[item["uri"]] = bytes([i]) * (100 + 37 * i)
    entries.update(extra or {})
    return entries


def write_entries(path: Path, entries: dict[str, bytes], *, store: bool = True) -> Path:
    """Write entries in canonical layout, all STORED as in a signed package (what an attacker
    who rewrites a signed package produces, so each attack reaches the step it targets)."""
    with path.open("wb") as f:
        w = ZipWriter(f)
        for name in canonical_order(entries):
            w.add(name, entries[name], compress=False if store else None)
        w.close()
    return path


def read_entries(path: Path) -> dict[str, bytes]:
    with ZipReader(path) as r:
        return {n: r.read(n) for n in r.names()}


def signed_copy(src: Path, dst: Path, key: PrivateKey = ALICE, *, name: str = "alice/robot",
                version: str = "1.0.0") -> Path:
    from arfsec.security.sign import sign_package

    shutil.copyfile(src, dst)
    sign_package(dst, key, name=name, version=version)
    return dst


def rewrite(path: Path, mutate: Callable[[dict[str, bytes]], object], out: Path | None = None) -> Path:
    """Read every entry, let `mutate` change the dict, write a canonical package again."""
    entries = read_entries(path)
    mutate(entries)
    return write_entries(out or path, entries)


def envelope_obj(entries: dict[str, bytes]) -> dict[str, Any]:
    obj: dict[str, Any] = json.loads(entries[ENVELOPE_PATH])
    return obj


def resign_payload(payload: bytes, key: PrivateKey = ALICE, *, payload_type: str = PAYLOAD_TYPE) -> bytes:
    """A validly signed envelope over arbitrary payload bytes (for manifest-level attacks)."""
    sig = Signature(key.keyid, key.sign(pae(payload_type, payload)), key.public_key)
    return Envelope(payload_type, payload, (sig,)).to_json()


def payload_of(entries: dict[str, bytes]) -> bytes:
    return base64.b64decode(envelope_obj(entries)["payload"])


def snapshot(directory: Path) -> dict[str, bytes]:
    """Every file under `directory` with its bytes: compare before and after an attack."""
    return {str(p.relative_to(directory)): p.read_bytes() for p in sorted(directory.rglob("*")) if p.is_file()}
