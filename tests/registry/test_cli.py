"""`arf registry init` through the real CLI: what it prints, what it stores, and what it refuses."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import pytest
from tuf.api.metadata import Metadata, Root


def arf(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    out = subprocess.run([sys.executable, "-m", "arfsec", *args], capture_output=True, text=True, timeout=120)
    if check:
        assert out.returncode == 0, out.stderr
    return out


def test_init_prints_the_token_once_and_stores_only_its_hash(tmp_path):
    data = tmp_path / "reg"
    out = arf("registry", "init", "--data", str(data), "--json", "--bin-bits", "3")
    body = json.loads(out.stdout)
    assert set(body) == {"adminToken", "root"}
    token = body["adminToken"]
    root = Metadata[Root].from_bytes(Path(body["root"]).read_bytes())
    assert root.signed.version == 1 and root.signed.consistent_snapshot is True
    root.verify_delegate(Root.type, root)  # self-signed by its threshold of root keys
    stored = b"".join(p.read_bytes() for p in data.rglob("*") if p.is_file())
    assert token.encode() not in stored
    assert hashlib.sha256(token.encode()).hexdigest().encode() in stored
    assert oct((data / "keys").stat().st_mode & 0o777) == "0o700"
    assert all(oct(p.stat().st_mode & 0o777) == "0o600" for p in (data / "keys").iterdir())
    again = arf("registry", "init", "--data", str(data), check=False)
    assert again.returncode == 2 and "already holds a registry" in again.stderr


def test_root_keys_can_be_threshold_and_offline(tmp_path):
    data, offline = tmp_path / "reg", tmp_path / "offline"
    out = arf("registry", "init", "--data", str(data), "--json", "--bin-bits", "2", "--root-keys", "3",
              "--root-threshold", "2", "--root-key-out", str(offline))
    root = Metadata[Root].from_bytes(Path(json.loads(out.stdout)["root"]).read_bytes())
    assert len(root.signed.roles["root"].keyids) == 3 and root.signed.roles["root"].threshold == 2
    assert len(root.signatures) == 3
    assert sorted(p.name for p in offline.iterdir()) == ["root-1.pem", "root-2.pem", "root-3.pem"]
    assert not list((data / "keys").glob("root-*"))  # the server never holds them
    bad = arf("registry", "init", "--data", str(tmp_path / "x"), "--root-keys", "1", "--root-threshold", "2",
              check=False)
    assert bad.returncode == 2


def test_arf_help_lists_the_registry_commands():
    assert "registry" in arf("--help").stdout
    text = arf("registry", "--help").stdout
    assert all(cmd in text for cmd in ("init", "serve", "gc"))


@pytest.mark.slow
def test_init_defaults_to_2048_bins(tmp_path):
    """docs/registry.md "Choosing --bin-bits": 11 bits keeps a fresh client's metadata at 100,000
    versions under 256 KiB (benchmarks/bench_registry_tuf.py); the CLI and the library agree."""
    import sqlite3

    from registry.cli import DEFAULT_BIN_BITS as CLI_DEFAULT
    from registry.tufrepo import DEFAULT_BIN_BITS

    assert CLI_DEFAULT == DEFAULT_BIN_BITS == 11
    data = tmp_path / "reg"
    arf("registry", "init", "--data", str(data), "--json")
    with sqlite3.connect(data / "registry.db") as db:
        raw = db.execute("SELECT data FROM tuf_metadata WHERE role = 'targets' AND version = 1").fetchone()[0]
        bins = db.execute("SELECT count(*) FROM tuf_metadata WHERE role LIKE 'bins-%'").fetchone()[0]
    succinct = json.loads(raw)["signed"]["delegations"]["succinct_roles"]
    assert succinct["bit_length"] == 11 and bins == 2048
