"""Packages the page tests publish: the sample avatar, one whose metadata is hostile markup, one
with a protected LOD, all signed with the publisher's registered key."""

from __future__ import annotations

import json
from pathlib import Path

from arfsec.container import ZipReader, write_package
from arfsec.security import PrivateKey, protect_package
from tests.registry import helpers

HOSTILE_NAME = '<script>window.__pwned = 1</script><img src=x onerror="window.__pwned = 2">\u202eevil'
HOSTILE_DESCRIPTION = '<b>bold</b> <a href="javascript:window.__pwned=3">click</a> \u202egnp.exe'


def with_metadata(sample: Path, out: Path, **members: object) -> Path:
    """A copy of `sample` whose arf.json metadata has `members` set (unsigned, so sign it after)."""
    with ZipReader(sample) as r:
        entries = {n: r.read(n) for n in r.names() if not n.startswith("META-INF/")}
    doc = json.loads(entries["arf.json"])
    doc["metadata"].update(members)
    entries["arf.json"] = json.dumps(doc).encode("utf-8")
    write_package(out, entries)
    return out


def hostile(sample: Path, out: Path) -> Path:
    return with_metadata(sample, out, name=HOSTILE_NAME, description=HOSTILE_DESCRIPTION)


def protected(sample: Path, out: Path) -> Path:
    """The sample with its high LOD encrypted for a throwaway recipient (nobody here holds it)."""
    recipient = PrivateKey.generate("x25519")
    protect_package(sample, out, "lod:high_quality", recipients=[recipient.public_key], group=True)
    return out


def publish(publisher: helpers.Publisher, path: Path, tmp: Path, name: str, version: str = "1.0.0") -> dict:
    data = publisher.package(path, tmp, name, version)
    r = publisher.publish(data, name, version)
    assert r.status_code == 201, r.text
    return r.json()
