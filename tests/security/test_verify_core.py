"""The no-I/O verification core (issue 12 item 9): bytes and container facts in, decisions out."""

from __future__ import annotations

import ast
import hashlib
from pathlib import Path

import pytest

from arfsec.errors import HashMismatch, MissingEntry, SizeMismatch, UnexpectedEntry
from arfsec.security import TrustPolicy
from arfsec.security._hashing import Digest
from arfsec.security.dsse import ENVELOPE_PATH
from arfsec.security.verify_core import VerificationCore
from tests.conftest import ROOT
from tests.security.helpers import ALICE, BOB, read_entries


def _fed(signed: Path, policy: TrustPolicy) -> tuple[VerificationCore, dict[str, bytes]]:
    entries = read_entries(signed)
    core = VerificationCore(policy)
    core.load_envelope(entries[ENVELOPE_PATH])
    return core, entries


def test_the_core_decides_from_bytes_alone(signed: Path) -> None:
    core, entries = _fed(signed, TrustPolicy([ALICE.public_key]))
    names = list(entries)
    assert core.check_entry_set(names, {n: len(d) for n, d in entries.items()}, complete=True) == ()
    core.check_document(entries["arf.json"])
    for n, d in entries.items():
        if n not in ("arf.json", ENVELOPE_PATH):
            core.check_entry(n, Digest(len(d), hashlib.sha256(d).digest()))
    decision = core.decide_trust()
    assert decision.trusted and decision.trusted_signers == (ALICE.keyid,)
    other, _ = _fed(signed, TrustPolicy([BOB.public_key]))
    other.check_entry_set(names, {}, complete=False)
    other.check_document(entries["arf.json"])
    assert not other.decide_trust().trusted


def test_the_core_refuses_each_step(signed: Path) -> None:
    core, entries = _fed(signed, TrustPolicy([ALICE.public_key]))
    names = [n for n in entries if n != "meshes/body.glb"]
    assert core.check_entry_set(names, {}, complete=False) == ("meshes/body.glb",)
    with pytest.raises(MissingEntry):
        core.check_entry_set(names, {}, complete=True)
    with pytest.raises(UnexpectedEntry):
        core.check_entry_set([*entries, "extra.bin"], {}, complete=False)
    with pytest.raises(SizeMismatch):
        core.check_entry_set(list(entries), {"meshes/body.glb": 1}, complete=False)
    with pytest.raises(HashMismatch):
        core.check_entry("meshes/body.glb", Digest(len(entries["meshes/body.glb"]), bytes(32)))


def test_the_core_does_no_io_and_signing_uses_no_private_verification_class() -> None:
    core = (ROOT / "arfsec" / "security" / "verify_core.py").read_text()
    tree = ast.parse(core)
    imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {(n.module or "").split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert not imported & {"os", "io", "pathlib", "socket", "httpx", "tempfile"}
    calls = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
    assert "open" not in calls
    assert "_Verification" not in (ROOT / "arfsec" / "security" / "sign.py").read_text()
