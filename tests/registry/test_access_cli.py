"""The access-control CLI contract through real `arf` processes against the real server:
`arf user create --json`, `arf publish --visibility gated`, `arf access request|list|approve`,
`arf licence take|list|revoke`, `arf token create|list|revoke`, and a refusal by the server's
policy exiting 5 with the rule named (as `arf policy check` does)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from tests.registry import helpers
from tests.registry.helpers import arf as _arf
from tests.registry.helpers import json_ok as _ok


def test_gated_flow_through_the_cli(server, sample_package, tmp_path):
    admin, alice_home, bob_home = tmp_path / "admin", tmp_path / "alice", tmp_path / "bob"
    root = str(server.root_path)
    _ok(_arf(admin, "login", server.url, "--token-stdin", "--root", root, "--json", stdin=server.token))
    suffix = os.urandom(3).hex()
    alice_token = _ok(_arf(admin, "user", "create", f"alice{suffix}", "--json"))["token"]
    bob_token = _ok(_arf(admin, "user", "create", f"bob{suffix}", "--json"))["token"]
    assert alice_token.startswith("arfreg_") and alice_token != bob_token
    users = _ok(_arf(admin, "user", "list", "--json"))["users"]
    assert {f"alice{suffix}", f"bob{suffix}"} <= {u["user"] for u in users}
    for home, token in ((alice_home, alice_token), (bob_home, bob_token)):
        _ok(_arf(home, "login", server.url, "--token-stdin", "--root", root, "--json", stdin=token))
    # alice: a key, a signed package, published gated
    _ok(_arf(alice_home, "keys", "generate", "main", "--json"))
    _ok(_arf(alice_home, "keys", "register", "main", "--json"))
    pkg = tmp_path / "avatar.arf"
    pkg.write_bytes(sample_package.read_bytes())
    name = f"alice{suffix}/avatar"
    _ok(_arf(alice_home, "sign", str(pkg), "--key", "main", "--name", name, "--version", "1.0.0", "--json"))
    published = _ok(_arf(alice_home, "publish", str(pkg), "--visibility", "gated", "--json"))
    assert published["name"] == name
    # bob is refused by rule, exit 5
    out = _arf(bob_home, "pull", f"{name}@1.0.0", "-o", str(tmp_path / "bob.arf"), "--json")
    assert out.returncode == 5, (out.stdout, out.stderr)
    refusal = json.loads(out.stdout)
    assert refusal["ok"] is False and "gated-avatar" in json.dumps(refusal)
    human = _arf(bob_home, "pull", f"{name}@1.0.0", "-o", str(tmp_path / "bob.arf"))
    assert human.returncode == 5 and "gated-avatar" in human.stderr and "Traceback" not in human.stderr
    assert not (tmp_path / "bob.arf").exists()
    refused_licence = _arf(bob_home, "licence", "take", f"{name}@1.0.0", "--json")
    assert refused_licence.returncode == 5 and "gated-needs-approval" in refused_licence.stdout
    # request, approve, licence, pull
    _ok(_arf(bob_home, "access", "request", name, "--message", "for my stream", "--json"))
    listed = _ok(_arf(alice_home, "access", "list", name, "--json"))
    assert [(r["user"], r["status"], r["message"]) for r in listed["requests"]] == [
        (f"bob{suffix}", "pending", "for my stream")]
    _ok(_arf(alice_home, "access", "approve", name, f"bob{suffix}", "--json"))
    lic = _ok(_arf(bob_home, "licence", "take", f"{name}@1.0.0", "--days", "2", "--json"))
    pulled = _ok(_arf(bob_home, "pull", f"{name}@1.0.0", "-o", str(tmp_path / "bob.arf"), "--json"))
    assert pulled["sha256"] == published["sha256"]
    assert helpers.sha256((tmp_path / "bob.arf").read_bytes()) == published["sha256"]
    # alice revokes; bob is refused again
    assert [x["id"] for x in _ok(_arf(alice_home, "licence", "list", "--json"))["licences"]] == [lic["id"]]
    _ok(_arf(alice_home, "licence", "revoke", lic["id"], "--json"))
    again = _arf(bob_home, "pull", f"{name}@1.0.0", "-o", str(tmp_path / "again.arf"), "--json")
    assert again.returncode == 5 and "gated-avatar" in again.stdout


def test_token_commands(server, tmp_path):
    home = tmp_path / "admin"
    _ok(_arf(home, "login", server.url, "--token-stdin", "--root", str(server.root_path), "--json",
             stdin=server.token))
    made = _ok(_arf(home, "token", "create", "--scope", "read", "--days", "7", "--name", "ci", "--json"))
    assert made["token"].startswith("arfreg_") and made["scopes"] == ["read"]
    listed = _ok(_arf(home, "token", "list", "--json"))["tokens"]
    assert any(t["id"] == made["id"] and "token" not in t for t in listed)
    _ok(_arf(home, "token", "revoke", str(made["id"]), "--json"))
    with server.client(made["token"]) as c:
        assert c.get("/api/v1/whoami").status_code == 401
    bad = _arf(home, "token", "create", "--scope", "write", "--json")
    assert bad.returncode != 0 and json.loads(bad.stdout)["ok"] is False


def test_protect_for_the_registry_pull_gets_a_grant_and_it_opens_the_protected_lod(server, sample_package, tmp_path):
    admin, alice_home, bob_home = tmp_path / "admin", tmp_path / "alice", tmp_path / "bob"
    root = str(server.root_path)
    _ok(_arf(admin, "login", server.url, "--token-stdin", "--root", root, "--json", stdin=server.token))
    suffix = os.urandom(3).hex()
    tokens = {who: _ok(_arf(admin, "user", "create", f"{who}{suffix}", "--json"))["token"] for who in ("alice", "bob")}
    for home, who in ((alice_home, "alice"), (bob_home, "bob")):
        _ok(_arf(home, "login", server.url, "--token-stdin", "--root", root, "--json", stdin=tokens[who]))
    _ok(_arf(alice_home, "keys", "generate", "main", "--json"))
    _ok(_arf(alice_home, "keys", "register", "main", "--json"))
    pkg = tmp_path / "avatar.arf"
    pkg.write_bytes(sample_package.read_bytes())
    protected = _ok(_arf(alice_home, "protect", str(pkg), "--items", "lod:high_quality", "--registry", "--json"))
    assert protected["keyUri"] == server.url + "/api/v1/key-release"
    name = f"alice{suffix}/locked"
    _ok(_arf(alice_home, "sign", str(pkg), "--key", "main", "--name", name, "--version", "1.0.0", "--json"))
    _ok(_arf(alice_home, "publish", str(pkg), "--json"))
    _ok(_arf(bob_home, "licence", "take", f"{name}@1.0.0", "--json"))
    _ok(_arf(bob_home, "keys", "generate", "device", "--type", "x25519", "--json"))
    _ok(_arf(bob_home, "keys", "register", "device", "--json"))
    out = tmp_path / "got.arf"
    pulled = _ok(_arf(bob_home, "pull", f"{name}@1.0.0", "-o", str(out), "--json"))
    grant = Path(str(out) + ".grant")
    assert pulled["grant"]["grant"] == str(grant) and grant.exists() and pulled["grant"]["refused"] == []
    assert sorted(pulled["grant"]["kids"]) == sorted({c["kid"] for c in protected["configurations"]})
    assert oct(grant.stat().st_mode & 0o777) == "0o600"
    _ok(_arf(bob_home, "unprotect", str(out), "--grant", str(grant), "-o", str(tmp_path / "clear.arf"), "--json"))
    assert _arf(bob_home, "validate", "--strict", str(tmp_path / "clear.arf")).returncode == 0
