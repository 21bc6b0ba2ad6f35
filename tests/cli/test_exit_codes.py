"""Every documented exit code, produced through the CLI (README "Exit codes", arfsec.errors).

Also: unpack, pack, verify of a signed package round-trips (exit 0); a flipped bit anywhere in
a signed package exits 4 and never prints "trusted"; `unpack -o ../x` is not a false alarm.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from arfsec.cli import app
from arfsec.errors import EXIT_CODES, ExitCode
from tests.security.helpers import signed_copy

runner = CliRunner()
ALICE_PUB = Path(__file__).resolve().parents[2] / "keys_test" / "alice-ed25519.pub.pem"
PASS = "correct horse battery"


def arf(*args: str, env: dict[str, str] | None = None):  # type: ignore[no-untyped-def]
    return runner.invoke(app, list(args), env=env or {})


@pytest.fixture(autouse=True)
def _home(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> Path:
    home = tmp_path_factory.mktemp("home")
    monkeypatch.setenv("ARFSEC_HOME", str(home))
    monkeypatch.delenv("ARFSEC_PASSPHRASE", raising=False)
    return home


@pytest.fixture(scope="module")
def signed(small_sample: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return signed_copy(small_sample, tmp_path_factory.mktemp("signed") / "avatar.arf")


def test_the_table_is_the_documented_one() -> None:
    assert sorted(EXIT_CODES) == [0, 1, 2, 3, 4, 5, 6, 7, 130]
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    for code in EXIT_CODES:
        assert f"| {code} |" in readme, f"README's exit code table lacks {code}"


def test_every_documented_failure(signed: Path, small_sample: Path, tmp_path: Path) -> None:
    codes: dict[int, int] = {}

    def check(expected: int, *args: str, env: dict[str, str] | None = None) -> None:
        res = arf(*args, env=env)
        assert res.exit_code == expected, (args, res.output)
        assert "Traceback" not in res.output
        js = arf(*args, "--json", env=env) if "--json" not in args else res
        if expected:
            assert json.loads(js.stdout)["ok"] is False, js.stdout
        codes[expected] = codes.get(expected, 0) + 1

    junk = tmp_path / "junk.arf"
    junk.write_bytes(b"PK\x03\x04 not really a zip")
    claims = tmp_path / "claims.json"
    claims.write_text('{"subject": "mallory"}')
    check(ExitCode.OK, "validate", str(small_sample))
    check(ExitCode.MALFORMED, "validate", str(junk))
    check(ExitCode.MALFORMED, "verify", str(junk))  # malformed and not signed
    check(ExitCode.USAGE, "validate", str(small_sample), "--no-such-option")
    check(ExitCode.USAGE, "inspect", str(tmp_path / "missing.arf"))
    check(ExitCode.UNTRUSTED, "verify", str(signed))
    check(ExitCode.INTEGRITY, "verify", str(small_sample))  # not signed: nothing vouches for it
    check(ExitCode.DENIED, "policy", "check", str(small_sample), "--claims", str(claims), "--action", "download")
    check(ExitCode.CREDENTIALS, "sign", str(small_sample), "--key", "nobody")  # unknown key
    assert arf("keys", "generate", "alice", env={"ARFSEC_PASSPHRASE": PASS}).exit_code == 0
    check(ExitCode.CREDENTIALS, "sign", str(small_sample), "--key", "alice")  # no passphrase, no terminal
    check(ExitCode.CREDENTIALS, "sign", str(small_sample), "--key", "alice",
          env={"ARFSEC_PASSPHRASE": "wrong passphrase"})

    busy = tmp_path / "busy.arf"
    shutil.copy(signed, busy)
    from arfsec.container.inplace import write_lock

    with write_lock(busy):
        check(ExitCode.BUSY, "sign", str(busy), "--key", "alice", env={"ARFSEC_PASSPHRASE": PASS})
    interrupted = tmp_path / "interrupted.arf"
    shutil.copy(signed, interrupted)
    journal = _journal_of(interrupted)
    journal.write_bytes(b"")
    journal.chmod(0o600)
    check(ExitCode.BUSY, "verify", str(interrupted))
    assert set(codes) == {0, 1, 2, 3, 4, 5, 6, 7}  # 130: tests/cli/test_boundary.py


def _journal_of(path: Path) -> Path:
    from arfsec.container import inplace

    return inplace.journal_path(path)


def test_unpack_pack_verify_round_trips(signed: Path, tmp_path: Path) -> None:
    unpacked = tmp_path / "sub" / ".." / "unpacked"  # `./sub/../x` is x, not an escape
    (tmp_path / "sub").mkdir()
    res = arf("unpack", str(signed), "-o", str(unpacked))
    assert res.exit_code == 0, res.output
    again = tmp_path / "again.arf"
    res = arf("pack", str(tmp_path / "unpacked"), "-o", str(again), "--json")
    assert res.exit_code == 0 and json.loads(res.stdout)["keptSignature"] is True
    assert again.read_bytes() == signed.read_bytes()
    assert arf("verify", str(again), "--trust", str(ALICE_PUB)).exit_code == 0
    refused = arf("pack", str(tmp_path / "unpacked"), "-o", str(tmp_path / "d.arf"), "--deflate")
    assert refused.exit_code == 2 and "META-INF/arfsec/" in refused.stderr
    assert not (tmp_path / "d.arf").exists()


def test_unpack_to_a_parent_relative_folder(signed: Path, tmp_path: Path) -> None:
    work = tmp_path / "work"
    work.mkdir()
    old = Path.cwd()
    os.chdir(work)
    try:
        res = arf("unpack", str(signed), "-o", "../elsewhere/x")
    finally:
        os.chdir(old)
    assert res.exit_code == 0, res.output
    assert (tmp_path / "elsewhere" / "x" / "arf.json").is_file()


def _assert_flips_exit_4(signed: Path, tmp_path: Path, offsets: list[int]) -> None:
    data = signed.read_bytes()
    bad = tmp_path / "bad.arf"
    for offset in offsets:
        flipped = bytearray(data)
        flipped[offset] ^= 0x10
        bad.write_bytes(flipped)
        res = arf("verify", str(bad), "--trust", str(ALICE_PUB))
        assert res.exit_code == 4, (offset, res.output)
        assert "trusted" not in res.stdout.replace("NOT trusted", ""), (offset, res.stdout)


def test_a_flipped_bit_in_a_signed_package_exits_4(signed: Path, tmp_path: Path) -> None:
    """Every region: first header, entry data (a CRC mismatch), the envelope, the central
    directory and the end records."""
    size = signed.stat().st_size
    _assert_flips_exit_4(signed, tmp_path, sorted({0, 7, 30, size // 3, size // 2, size - 3000, size - 1500,
                                                   size - 600, size - 200, size - 60, size - 22, size - 10, size - 1}))


@pytest.mark.slow
def test_a_flipped_bit_anywhere_in_a_signed_package_exits_4(signed: Path, tmp_path: Path) -> None:
    size = signed.stat().st_size
    tail = size - 4096  # the envelope, central directory and end records are dense: test them closely
    offsets = {*range(0, size, max(1, size // 100)), *range(max(0, tail), size, 13)}
    _assert_flips_exit_4(signed, tmp_path, sorted(offsets))
