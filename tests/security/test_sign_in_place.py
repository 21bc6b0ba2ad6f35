"""Signing in place: only the tail is written, the result is byte for byte the copy's, and a
signing killed at any step leaves a package that arfsec refuses until `arf recover` restores
the last complete one (SECURITY.md section 0, rule 7)."""

from __future__ import annotations

import datetime as dt
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from click.testing import CliRunner

from arfsec.cli import app
from arfsec.container import ZipReader, recover
from arfsec.container.inplace import journal_path, locked
from arfsec.errors import InterruptedWrite, PackageBusy
from arfsec.security import TrustPolicy, sign_package, verify_package
from arfsec.security.dsse import ENVELOPE_PATH
from tests.security.helpers import ALICE, BOB, REGISTRY, minimal_entries, snapshot, write_entries

ROOT = Path(__file__).resolve().parents[2]
NOW = dt.datetime(2025, 1, 31, 12, 0, tzinfo=dt.UTC)
BOTH = TrustPolicy([ALICE.public_key, REGISTRY.public_key], threshold=2)
TRUST_ALICE = TrustPolicy([ALICE.public_key])


def _stored(path: Path) -> Path:
    return write_entries(path, minimal_entries({"data/blob.bin": os.urandom(200_000)}))


def _tail_start(path: Path) -> int:
    with ZipReader(path) as r:
        return r.info(ENVELOPE_PATH).offset if ENVELOPE_PATH in r else r.central_directory[0]


def test_a_stored_package_is_signed_in_place(tmp_path: Path) -> None:
    pkg = _stored(tmp_path / "p.arf")
    before, inode, start = pkg.read_bytes(), pkg.stat().st_ino, _tail_start(pkg)
    result = sign_package(pkg, ALICE, name="alice/x", version="1.0.0")
    assert result.in_place and result.to_dict()["inPlace"] is True
    assert pkg.stat().st_ino == inode
    assert pkg.read_bytes()[:start] == before[:start]  # not one signed byte was written again
    verify_package(pkg, policy=TRUST_ALICE)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.arf"]


def test_in_place_and_by_copy_give_identical_bytes(tmp_path: Path) -> None:
    a = _stored(tmp_path / "a.arf")
    b = tmp_path / "b.arf"
    b.write_bytes(a.read_bytes())
    assert sign_package(a, ALICE, name="alice/x", version="1.0.0", now=NOW).in_place
    assert not sign_package(b, ALICE, name="alice/x", version="1.0.0", now=NOW, rewrite=True).in_place
    assert a.read_bytes() == b.read_bytes()
    assert sign_package(a, REGISTRY).in_place and not sign_package(b, REGISTRY, rewrite=True).in_place
    assert a.read_bytes() == b.read_bytes()


def test_countersign_and_resign_write_only_the_envelope(tmp_path: Path) -> None:
    pkg = _stored(tmp_path / "p.arf")
    sign_package(pkg, ALICE, name="alice/x", version="1.0.0")
    start = _tail_start(pkg)
    signed = pkg.read_bytes()
    result = sign_package(pkg, REGISTRY)
    assert result.in_place and result.countersigned and result.signatures == 2
    assert pkg.read_bytes()[:start] == signed[:start]
    verify_package(pkg, policy=BOTH)
    result = sign_package(pkg, BOB, name="bob/x", version="2.0.0", replace=True)
    assert result.in_place and result.signatures == 1
    verify_package(pkg, policy=TrustPolicy([BOB.public_key]))


def test_a_compressed_or_foreign_package_is_copied(tmp_path: Path) -> None:
    deflated = write_entries(tmp_path / "d.arf", minimal_entries(), store=False)  # arf.json DEFLATEd
    inode = deflated.stat().st_ino
    assert not sign_package(deflated, ALICE, name="alice/x", version="1.0.0").in_place
    assert deflated.stat().st_ino != inode  # renamed over: the atomic copy
    verify_package(deflated, policy=TRUST_ALICE)
    # ...and from then on it is in signed form, so the countersignature goes in place
    assert sign_package(deflated, REGISTRY).in_place

    foreign = tmp_path / "f.arf"
    with zipfile.ZipFile(foreign, "w", zipfile.ZIP_STORED) as z:  # real times, zipfile's headers
        for name, data in minimal_entries().items():
            z.writestr(name, data)
    assert not sign_package(foreign, ALICE, name="alice/x", version="1.0.0").in_place
    verify_package(foreign, policy=TRUST_ALICE)


def test_a_package_it_may_not_write_is_signed_by_copy(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # (chmod 0444 does not stop root, who runs CI here: refuse the read-write open instead)
    pkg = _stored(tmp_path / "p.arf")
    real_open = os.open

    def no_write(file, flags, *args, **kwargs):  # type: ignore[no-untyped-def]
        if Path(file) == pkg and flags & os.O_RDWR:
            raise PermissionError(13, "Permission denied", str(file))
        return real_open(file, flags, *args, **kwargs)

    monkeypatch.setattr(os, "open", no_write)
    assert not sign_package(pkg, ALICE, name="alice/x", version="1.0.0").in_place
    monkeypatch.undo()
    verify_package(pkg, policy=TRUST_ALICE)


def test_a_symbolic_link_is_replaced_not_written_through(tmp_path: Path) -> None:
    target = _stored(tmp_path / "target.arf")
    original = target.read_bytes()
    link = tmp_path / "link.arf"
    link.symlink_to(target)
    assert not sign_package(link, ALICE, name="alice/x", version="1.0.0").in_place
    assert target.read_bytes() == original and not link.is_symlink()
    verify_package(link, policy=TRUST_ALICE)


def test_a_package_being_signed_is_not_signed_twice(tmp_path: Path) -> None:
    pkg = _stored(tmp_path / "p.arf")
    before = snapshot(tmp_path)
    with open(pkg, "rb") as f, locked(f, pkg), pytest.raises(PackageBusy):
        sign_package(pkg, ALICE, name="alice/x", version="1.0.0")
    assert snapshot(tmp_path) == before


# --- killed mid-signature: a real process exit between the steps ---------------------------

CRASH = r"""
import os, sys
from pathlib import Path
from arfsec.container import inplace
from arfsec.security import sign_package
from tests.security.helpers import REGISTRY

stage, path = sys.argv[1], Path(sys.argv[2])
real_apply, real_journal = inplace._apply, inplace._write_journal

def die():
    os._exit(9)  # no finally blocks, no cleanup: as a power cut or SIGKILL

def torn_journal(journal, header, original):
    with os.fdopen(os.open(journal, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600), "wb") as j:
        j.write(header + original[: len(original) // 2])
        j.flush(); os.fsync(j.fileno())
    die()

def half_tail(f, offset, tail):
    f.seek(offset); f.write(tail[: len(tail) // 2]); f.flush(); os.fsync(f.fileno())
    die()

def whole_tail(f, offset, tail):
    real_apply(f, offset, tail)
    die()

if stage == "journal":
    inplace._write_journal = torn_journal
elif stage == "before-tail":
    inplace._apply = lambda f, offset, tail: die()
elif stage == "half-tail":
    inplace._apply = half_tail
elif stage == "tail-written":
    inplace._apply = whole_tail
sign_package(path, REGISTRY)
"""


@pytest.mark.parametrize(("stage", "action"), [("journal", "discarded"), ("before-tail", "rolled_back"),
                                                ("half-tail", "rolled_back"), ("tail-written", "rolled_back")])
def test_a_killed_countersignature_is_refused_then_recovered(tmp_path: Path, stage: str, action: str) -> None:
    pkg = _stored(tmp_path / "p.arf")
    sign_package(pkg, ALICE, name="alice/x", version="1.0.0")
    signed = pkg.read_bytes()
    proc = subprocess.run([sys.executable, "-c", CRASH, stage, str(pkg)], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 9, proc.stderr
    assert journal_path(pkg).exists()
    # Whatever the tail holds now, nothing reads it as a package...
    with pytest.raises(InterruptedWrite, match="arf recover"):
        verify_package(pkg, policy=TRUST_ALICE)
    with pytest.raises(InterruptedWrite):
        sign_package(pkg, REGISTRY)
    # ...until recovery puts back the last complete state: alice's signature alone.
    assert recover(pkg).action == action
    assert pkg.read_bytes() == signed
    assert not journal_path(pkg).exists()
    verify_package(pkg, policy=TRUST_ALICE)
    assert sign_package(pkg, REGISTRY).in_place  # and signing simply works again
    verify_package(pkg, policy=BOTH)


def test_cli_pack_store_sign_in_place_and_recover(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    src = tmp_path / "src"
    src.mkdir()
    for name, data in minimal_entries().items():
        (src / name).parent.mkdir(parents=True, exist_ok=True)
        (src / name).write_bytes(data)
    pkg = tmp_path / "p.arf"
    runner = CliRunner()
    home = tmp_path / "home"
    monkeypatch.setenv("ARFSEC_HOME", str(home))
    monkeypatch.setenv("ARFSEC_PASSPHRASE", "correct horse")
    res = runner.invoke(app, ["pack", str(src), "-o", str(pkg), "--store", "--json"])
    assert res.exit_code == 0, res.output
    with ZipReader(pkg) as r:
        assert {e.method for e in r.entries} == {0}
    assert runner.invoke(app, ["keys", "generate", "alice"]).exit_code == 0
    res = runner.invoke(app, ["sign", str(pkg), "--key", "alice", "--name", "alice/x", "--version", "1.0.0", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["inPlace"] is True
    signed = pkg.read_bytes()

    journal_path(pkg).write_bytes(b"")  # as a signing killed while writing its journal leaves it
    journal_path(pkg).chmod(0o600)
    res = runner.invoke(app, ["verify", str(pkg), "--json"])
    assert res.exit_code == 7 and json.loads(res.stdout)["error"] == "interrupted_write"  # busy or interrupted
    res = runner.invoke(app, ["recover", str(pkg), "--json"])
    assert res.exit_code == 0 and json.loads(res.stdout)["action"] == "discarded"
    assert pkg.read_bytes() == signed
    res = runner.invoke(app, ["recover", str(pkg)])
    assert res.exit_code == 0 and "nothing to recover" in res.stdout
    res = runner.invoke(app, ["sign", str(pkg), "--key", "alice", "--replace", "--name", "alice/x", "--version",
                              "1.0.1", "--rewrite", "--json"])
    assert res.exit_code == 0 and json.loads(res.stdout)["inPlace"] is False


@pytest.mark.parametrize("writer", ["auth-features", "protect", "unprotect", "tracks"])
def test_every_writer_of_a_package_takes_its_lock(small_sample: Path, tmp_path: Path, writer: str) -> None:
    # A copy-rewriter racing an in-place signature would rename its output over the new
    # tail and drop it unseen: each one takes the package's lock instead.
    import shutil

    import numpy as np

    from arfsec.security import KeyRing, did_key_from_public, protect_package, set_auth_features, unprotect_package
    from arfsec.tracks import add_track
    from tests.security.helpers import VERIFIER

    pkg = tmp_path / "p.arf"
    shutil.copyfile(small_sample, pkg)
    before = snapshot(tmp_path)
    calls = {
        "auth-features": lambda: set_auth_features(pkg, recipient=VERIFIER.public_key,
                                                   public_key_uri=did_key_from_public(VERIFIER.public_key),
                                                   face=np.ones(8, np.float32)),
        "protect": lambda: protect_package(pkg, None, "mesh:0", recipients=[VERIFIER.public_key]),
        "unprotect": lambda: unprotect_package(pkg, tmp_path / "clear.arf", KeyRing()),
        "tracks": lambda: add_track(pkg, "smile", b""),
    }
    with open(pkg, "rb") as f, locked(f, pkg), pytest.raises(PackageBusy):
        calls[writer]()
    assert snapshot(tmp_path) == before
    # ...and none of them writes over what an interrupted signature left, or says to wait for it
    journal_path(pkg).write_bytes(b"")
    with pytest.raises(InterruptedWrite, match="arf recover"):
        calls[writer]()
