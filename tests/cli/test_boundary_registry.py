"""The registry client's everyday mistakes, each driven through every command it applies to.

tests/cli/test_boundary.py drives the path mistakes (missing input, a directory, a missing
or read-only output folder) through these commands with the rest of `arf`; this file adds the
ones that need a login or a server, against a real `arf registry serve` (uvicorn in its own
process, SQLite and files) where one is needed:

- no passphrase and no terminal where the token is sealed or unsealed: exit 6 at once, one
  line naming `--passphrase-file` and `ARFSEC_PASSPHRASE`, nothing sent;
- not logged in: exit 2, one line naming the registry and `arf login`;
- an unknown key (`keys register`): exit 6 naming the key;
- a token the registry refuses (`login` with a bad token): exit 6, nothing stored.

Every row: no traceback, the documented exit code, one line on stderr, valid JSON under
`--json` with `ok: false` and the same code.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from arfsec.cli import app
from tests.registry import conftest as registry_fixtures
from tests.registry.conftest import Server, make_server, new_engine

sample_package = registry_fixtures.sample_package
_cleanup_services = registry_fixtures._cleanup_services

pytestmark = pytest.mark.slow  # a server process per module (about 5 s to start on this machine)
runner = CliRunner()
PASS = "boundary test passphrase"
PKG_REF = "alice/avatar@1.0.0"

# command -> arguments; {url} is the server, {pkg} alice's signed package.
NEEDS_PASSPHRASE: dict[str, list[str]] = {  # the token is sealed (login) or unsealed (the rest)
    "login": ["{url}", "--token-stdin", "--root", "{root}"],
    "whoami": [],
    "keys register": ["alice"],
    "publish": ["{pkg}"],
    "yank": [PKG_REF, "--reason", "broken"],
}
NOT_LOGGED_IN: dict[str, list[str]] = {
    "whoami": [],
    "logout": [],
    "keys register": ["alice"],
    "publish": ["{pkg}"],
    "pull": [PKG_REF],
    "search": ["avatar"],
    "info": ["alice/avatar"],
    "yank": [PKG_REF, "--reason", "broken"],
}


def _invoke(cmd: str, args: list[str], env: dict[str, str | None], stdin: str | None = None) -> tuple[int, str, str]:
    res = runner.invoke(app, [*cmd.split(), *args], env=env, input=stdin)
    return res.exit_code, res.stdout, res.stderr


def _assert_one_failure(cmd: str, args: list[str], env: dict[str, str | None], *, code: int, error: str,
                 names: list[str], stdin: str | None = None) -> dict[str, Any]:
    """Run `cmd` as text and as --json; check the contract of the boundary; return the JSON."""
    got, out, err = _invoke(cmd, args, env, stdin)
    for text in (out, err):
        assert "Traceback" not in text and 'File "' not in text, text
    assert got == code, (cmd, out, err)
    assert len(err.strip().splitlines()) == 1, err
    for name in names:
        assert name in err, (name, err)
    got, out, err = _invoke(cmd, [*args, "--json"], env, stdin)
    assert got == code, (cmd, out, err)
    report = json.loads(out)
    assert report["ok"] is False and report["exitCode"] == code and report["error"] == error, report
    return report


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory, sample_package: Path) -> Iterator[dict[str, Any]]:
    """A running registry; a home logged into it with alice's key registered; a second home
    with alice's key and no login; alice's signed package."""
    base = tmp_path_factory.mktemp("registry-boundary")
    with new_engine("sqlite-files") as eng:
        srv: Server = make_server(eng, base / "data").start()
        try:
            logged_in, fresh = base / "home", base / "fresh"
            pkg = base / "avatar.arf"
            pkg.write_bytes(sample_package.read_bytes())
            for home in (logged_in, fresh):
                env = {"ARFSEC_HOME": str(home), "ARFSEC_PASSPHRASE": PASS, "ARFSEC_REGISTRY": None}
                assert _invoke("keys generate", ["alice"], env)[0] == 0
            env = {"ARFSEC_HOME": str(logged_in), "ARFSEC_PASSPHRASE": PASS, "ARFSEC_REGISTRY": None}
            assert _invoke("sign", [str(pkg), "--key", "alice", "--name", "alice/avatar", "--version", "1.0.0"],
                           env)[0] == 0
            code, out, err = _invoke("login", [srv.url, "--token-stdin", "--root", str(srv.root_path)], env,
                                     srv.token + "\n")
            assert code == 0, (out, err)
            yield {"server": srv, "home": logged_in, "fresh": fresh, "pkg": pkg}
        finally:
            srv.stop()


def _fill(args: list[str], world: dict[str, Any]) -> list[str]:
    srv: Server = world["server"]
    return [a.format(url=srv.url, root=srv.root_path, pkg=world["pkg"]) for a in args]


@pytest.mark.parametrize("cmd", sorted(NEEDS_PASSPHRASE))
def test_no_passphrase_and_no_terminal(cmd: str, world: dict[str, Any]) -> None:
    """CliRunner's stdin is not a terminal: no prompt, exit 6 at once naming both sources."""
    home = world["home"]
    env: dict[str, str | None] = {"ARFSEC_HOME": str(home), "ARFSEC_PASSPHRASE": None, "ARFSEC_REGISTRY": None}
    before = sorted(p.relative_to(home) for p in home.rglob("*"))
    stdin = world["server"].token + "\n" if cmd == "login" else None
    report = _assert_one_failure(cmd, _fill(NEEDS_PASSPHRASE[cmd], world), env, code=6, error="passphrase_required",
                          names=["--passphrase-file", "ARFSEC_PASSPHRASE"], stdin=stdin)
    assert report["variable"] == "ARFSEC_PASSPHRASE"
    assert sorted(p.relative_to(home) for p in home.rglob("*")) == before  # nothing stored or replaced


@pytest.mark.parametrize("cmd", sorted(NOT_LOGGED_IN))
def test_not_logged_in(cmd: str, world: dict[str, Any]) -> None:
    env: dict[str, str | None] = {"ARFSEC_HOME": str(world["fresh"]), "ARFSEC_PASSPHRASE": PASS,
                                  "ARFSEC_REGISTRY": None}
    _assert_one_failure(cmd, _fill(NOT_LOGGED_IN[cmd], world), env, code=2, error="not_logged_in",
                 names=["not logged in", "arf login"])


def test_unknown_key(world: dict[str, Any]) -> None:
    env: dict[str, str | None] = {"ARFSEC_HOME": str(world["home"]), "ARFSEC_PASSPHRASE": PASS,
                                  "ARFSEC_REGISTRY": None}
    report = _assert_one_failure("keys register", ["bob"], env, code=6, error="key_not_found", names=["bob"])
    assert "bob" in report["message"]


def test_a_bad_token_is_a_credentials_failure(world: dict[str, Any], tmp_path: Path) -> None:
    srv: Server = world["server"]
    home = tmp_path / "home"
    env: dict[str, str | None] = {"ARFSEC_HOME": str(home), "ARFSEC_PASSPHRASE": PASS, "ARFSEC_REGISTRY": None}
    report = _assert_one_failure("login", [srv.url, "--token-stdin", "--root", str(srv.root_path)], env, code=6,
                          error="bad_token", names=["401", "arf login"], stdin="arfreg_not-a-token\n")
    assert report["ociCode"] == "UNAUTHORIZED" and report["status"] == 401
    assert not home.exists() or not any(home.rglob("*.json"))  # nothing stored
