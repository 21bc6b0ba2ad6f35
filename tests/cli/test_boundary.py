"""The one error boundary: every command, every everyday mistake, no traceback.

Each row names a command with `{in}` where its input path goes and `{out}` where its output
goes. The table must list every command of `arf` (a test checks it), so a new command is
driven through the same mistakes the day it is added.
"""

from __future__ import annotations

import errno
import json
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from arfsec.cli import app
from arfsec.cli._boundary import from_os_error
from arfsec.errors import NoSpace, PathIsDirectory, PathNotFound, PathNotPermitted

runner = CliRunner()

# command -> argument template; {in} is the input under test, {pkg} a real package.
INPUTS: dict[str, list[str]] = {
    "inspect": ["{in}"],
    "validate": ["{in}"],
    "unpack": ["{in}", "-o", "{out}"],
    "cat": ["{in}", "arf.json"],
    "recover": ["{in}"],
    "import": ["{in}", "-o", "{out}"],
    "export": ["{in}", "-o", "{out}"],
    "animate": ["{in}", "smile", "-o", "{out}.npz"],
    "sign": ["{in}", "--key", "alice"],
    "verify": ["{in}"],
    "protect": ["{in}", "--items", "mesh:0", "--recipient", "bob"],
    "unprotect": ["{in}", "--key", "bob", "-o", "{out}"],
    "stream encode": ["{in}", "-o", "{out}"],
    "stream dump": ["{in}"],
    "stream validate": ["{in}"],
    "tracks list": ["{in}"],
    "tracks add": ["{in}", "smile", "{in}", "-o", "{out}"],
    "tracks extract": ["{in}", "smile", "-o", "{out}"],
    "tracks import": ["{in}", "--avatar", "{in}"],
    "keys generate": ["k", "--passphrase-file", "{in}"],
    "keys import": ["k", "{in}"],
    "keys passwd": ["k", "--passphrase-file", "{in}"],
    "trust add": ["{in}"],
    "trust list": ["--trust-store", "{in}"],  # a directory
    "trust remove": ["k", "--trust-store", "{in}"],  # a directory
    "auth-features set": ["{in}", "--face", "{in}", "--recipient", "v"],
    "auth-features check": ["{in}", "--face", "{in}", "--key", "v"],
    "policy check": ["{in}", "--claims", "{in}", "--action", "animate"],
    "grant export": ["{in}", "--key", "bob", "-o", "{out}"],
    "grant show": ["{in}"],
    "pack": ["{in}", "-o", "{out}"],  # its input is a directory
    "convert": ["{in}", "-o", "{out}"],
    "record": ["{in}", "-o", "{out}", "--name", "live"],
    "scene export": ["{in}", "-o", "{out}"],
    "scene import": ["{in}"],
    # the registry client: every path is checked before anything is sent (no server needed)
    "login": ["http://127.0.0.1:9", "--token-stdin", "--root", "{in}"],
    "whoami": ["--passphrase-file", "{in}"],
    "keys register": ["alice", "--passphrase-file", "{in}"],
    "publish": ["{in}"],
    "pull": ["alice/avatar@1.0.0", "--passphrase-file", "{in}"],
    "search": ["avatar", "--passphrase-file", "{in}"],
    "info": ["alice/avatar", "--passphrase-file", "{in}"],
    "yank": ["alice/avatar@1.0.0", "--reason", "broken", "--passphrase-file", "{in}"],
    # access control (issue 14; their server-side refusals: tests/registry/test_access_cli.py)
    "user create": ["bob", "--passphrase-file", "{in}"],
    "user list": ["--passphrase-file", "{in}"],
    "user verify-age": ["bob", "30", "--passphrase-file", "{in}"],
    "token create": ["--passphrase-file", "{in}"],
    "token list": ["--passphrase-file", "{in}"],
    "token revoke": ["1", "--passphrase-file", "{in}"],
    "access request": ["alice/avatar", "--passphrase-file", "{in}"],
    "access list": ["alice/avatar", "--passphrase-file", "{in}"],
    "access approve": ["alice/avatar", "bob", "--passphrase-file", "{in}"],
    "access reject": ["alice/avatar", "bob", "--passphrase-file", "{in}"],
    "access visibility": ["alice/avatar", "gated", "--passphrase-file", "{in}"],
    "access grant": ["alice/avatar", "bob", "--passphrase-file", "{in}"],
    "access remove": ["alice/avatar", "bob", "--passphrase-file", "{in}"],
    "licence take": ["alice/avatar@1.0.0", "--passphrase-file", "{in}"],
    "licence list": ["--passphrase-file", "{in}"],
    "licence revoke": ["lic_0", "--passphrase-file", "{in}"],
    "keys unregister": ["0" * 64, "--passphrase-file", "{in}"],
}
# Commands whose only paths are outputs, or that take none.
OUTPUTS_ONLY: dict[str, list[str]] = {"sample": ["-o", "{out}"]}
NO_PATHS = {"schema", "keys list", "keys export", "keys delete", "policy show-default", "logout", "user signup"}
# Commands added by entry-point plugins (registry/): their own paths; the boundary still catches
# their failures by family (test_a_plugin_command_fails_through_the_boundary).
PLUGINS = {"registry"}  # a typer group, run by typer itself (its sub-commands are its own)
# The registry client's other mistakes (no passphrase, not logged in, unknown key, a bad token)
# are driven in tests/cli/test_boundary_registry.py, against a real `arf registry serve`.
DIRECTORY_INPUTS = {"pack", "trust list", "trust remove"}
# Every command that writes a file: {pkg} is a real package, {out} the output under test.
WRITERS: dict[str, list[str]] = {
    "sample": ["-o", "{out}"],
    "pack": ["{dir}", "-o", "{out}"],
    "import": ["{gltf}", "-o", "{out}"],
    "export": ["{pkg}", "-o", "{out}"],
    "animate": ["{pkg}", "smile", "-o", "{out}.npz"],
    "sign": ["{pkg}", "--key", "alice", "-o", "{out}"],
    "protect": ["{pkg}", "--items", "mesh:0", "--recipient", "bob", "-o", "{out}"],
    "unprotect": ["{pkg}", "--key", "bob", "-o", "{out}"],
    "stream encode": ["{json}", "-o", "{out}"],
    "tracks add": ["{pkg}", "smile", "{json}", "-o", "{out}"],
    "tracks extract": ["{pkg}", "smile", "-o", "{out}"],
    "grant export": ["{pkg}", "--key", "bob", "-o", "{out}"],
    "convert": ["{pkg}", "-o", "{out}"],
    "record": ["{pkg}", "-o", "{out}", "--name", "live", "--input", "{json}"],  # not an AAU stream: refused
    "scene export": ["{pkg}", "-o", "{out}"],
    "pull": ["alice/avatar@1.0.0", "-o", "{out}"],  # refused before the registry is asked
}


def _leaves(command: click.Command, prefix: tuple[str, ...] = ()) -> set[str]:
    if not isinstance(command, click.Group):
        return {" ".join(prefix)}
    ctx = click.Context(command)
    return set().union(*(_leaves(c, (*prefix, n)) for n in command.list_commands(ctx)
                         if (c := command.get_command(ctx, n)) is not None))


def _fill(template: list[str], **values: Path) -> list[str]:
    return [t.format(**{k: str(v) for k, v in values.items()}) for t in template]


def _run(cmd: str, args: list[str], *, env: dict[str, str] | None = None) -> tuple[int, str, str]:
    res = runner.invoke(app, [*cmd.split(), *args], env=env)
    return res.exit_code, res.stdout, res.stderr


def _no_traceback(*texts: str) -> None:
    for t in texts:
        assert "Traceback" not in t and 'File "' not in t, t


def test_the_table_lists_every_command() -> None:
    leaves = _leaves(app)
    listed = set(INPUTS) | set(OUTPUTS_ONLY) | NO_PATHS | (PLUGINS & leaves)
    assert leaves == listed, f"add these commands to the tables: {sorted(leaves - listed)}"


def _command(path: str) -> click.Command:
    command: click.Command = app
    for name in path.split():
        assert isinstance(command, click.Group)
        found = command.get_command(click.Context(command), name)
        assert found is not None, path
        command = found
    return command


def _required(path: str) -> list[str]:
    return [p.name or "" for p in _command(path).params if p.required]


@pytest.mark.parametrize("cmd", sorted(c for c in _leaves(app) - PLUGINS if _required(c)))
def test_a_required_argument_left_out_is_a_usage_error(cmd: str) -> None:
    """Every required argument and option is enforced by the parser: leaving it out is exit 2
    naming it, never a None that reaches the command (click 8.3+ takes `default=None` as given)."""
    code, out, err = _run(cmd, [])
    _no_traceback(out, err)
    assert code == 2 and "Missing" in err and "internal error" not in err, (out, err)
    code, out, err = _run(cmd, ["--json"])
    assert code == 2 and json.loads(out)["error"] == "usage", out


@pytest.mark.parametrize("cmd", sorted(INPUTS))
def test_missing_input(cmd: str, tmp_path: Path) -> None:
    missing = tmp_path / "missing.arf"
    args = _fill(INPUTS[cmd], **{"in": missing, "out": tmp_path / "out"})
    code, out, err = _run(cmd, args)
    _no_traceback(out, err)
    assert code == 2, (out, err)
    assert str(missing) in err and len(err.strip().splitlines()) == 1, err
    code, out, err = _run(cmd, [*args, "--json"])
    assert code == 2
    report = json.loads(out)
    assert report["ok"] is False and report["exitCode"] == 2 and report["error"] == "path_not_found"
    assert report["path"] == str(missing)
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing written


@pytest.mark.parametrize("cmd", sorted(set(INPUTS) - DIRECTORY_INPUTS))
def test_directory_given_as_a_file(cmd: str, tmp_path: Path) -> None:
    folder = tmp_path / "avatar"
    folder.mkdir()
    args = _fill(INPUTS[cmd], **{"in": folder, "out": tmp_path / "out"})
    code, out, err = _run(cmd, [*args, "--json"])
    _no_traceback(out, err)
    report = json.loads(out)
    assert code == 2 and report["error"] == "path_is_directory" and report["path"] == str(folder)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["avatar"]


def test_pack_of_a_file(tmp_path: Path) -> None:
    f = tmp_path / "a.arf"
    f.write_bytes(b"x")
    code, out, err = _run("pack", [str(f), "-o", str(tmp_path / "b.arf")])
    assert code == 2 and "is a file, not a directory" in err
    _no_traceback(out, err)


@pytest.fixture(scope="module")
def inputs(small_sample: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("inputs")
    folder = base / "dir"
    folder.mkdir()
    (base / "units.json").write_text("[]")
    (base / "model.gltf").write_text("{}")
    return {"pkg": small_sample, "dir": folder, "json": base / "units.json", "gltf": base / "model.gltf"}


@pytest.mark.parametrize("cmd", sorted(WRITERS))
def test_missing_output_folder_is_refused_before_any_work(cmd: str, inputs: dict[str, Path],
                                                          tmp_path: Path) -> None:
    folder = tmp_path / "nope"
    args = _fill(WRITERS[cmd], **inputs, out=folder / "out.arf")
    code, out, err = _run(cmd, [*args, "--json"], env={"ARFSEC_PASSPHRASE": "unused-passphrase"})
    _no_traceback(out, err)
    report = json.loads(out)
    assert code == 2 and report["error"] == "path_not_found" and report["path"] == str(folder), report
    assert f"mkdir -p {folder}" in report["message"]
    assert not folder.exists()


@pytest.mark.parametrize("cmd", sorted(WRITERS))
def test_output_that_is_a_directory(cmd: str, inputs: dict[str, Path], tmp_path: Path) -> None:
    target = tmp_path / "out.arf"
    target.mkdir()
    if cmd == "animate":
        target = tmp_path / "out.arf.npz"
        target.mkdir()
    args = _fill(WRITERS[cmd], **inputs, out=tmp_path / "out.arf")
    code, out, err = _run(cmd, [*args, "--json"])
    _no_traceback(out, err)
    assert code == 2 and json.loads(out)["error"] == "path_is_directory"


@pytest.fixture
def read_only_folder(tmp_path: Path) -> Iterator[Path]:
    """A folder nobody may write into: mode 0555, and for root (whom modes do not stop) a
    read-only tmpfs mounted on it (a real EROFS, as on a read-only volume)."""
    folder = tmp_path / "ro"
    folder.mkdir(mode=0o555)
    if os.geteuid() != 0:
        yield folder
        return
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(folder)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"running as root and cannot mount a read-only tmpfs: {mounted.stderr.strip()[:200]}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=False)


@pytest.mark.parametrize("cmd", sorted(WRITERS))
def test_read_only_output_folder(cmd: str, inputs: dict[str, Path], read_only_folder: Path) -> None:
    folder = read_only_folder
    args = _fill(WRITERS[cmd], **inputs, out=folder / "out.arf")
    code, out, err = _run(cmd, [*args, "--json"], env={"ARFSEC_PASSPHRASE": "unused-passphrase"})
    _no_traceback(out, err)
    report = json.loads(out)
    assert code == 2 and report["error"] == "path_not_permitted" and report["path"] == str(folder), report
    assert list(folder.iterdir()) == []


@pytest.mark.parametrize(("number", "kind", "words"), [
    (errno.ENOENT, PathNotFound, "does not exist"),
    (errno.EISDIR, PathIsDirectory, "is a directory"),
    (errno.EACCES, PathNotPermitted, "permission denied"),
    (errno.EROFS, PathNotPermitted, "read-only file system"),
    (errno.ENOSPC, NoSpace, "no space left"),
    (errno.EDQUOT, NoSpace, "no space left"),
])
def test_os_errors_become_typed_errors_naming_the_path(number: int, kind: type, words: str,
                                                       tmp_path: Path) -> None:
    err = from_os_error(OSError(number, os.strerror(number), str(tmp_path / "x.arf")))
    assert isinstance(err, kind) and words in err.message and str(tmp_path / "x.arf") in err.message
    assert err.exit_code == 2


def test_os_error_while_writing_maps_through_the_boundary(small_sample: Path, tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """A disk that fills up half-way (not caught by the pre-check) still ends in one line."""
    import arfsec.container.extract as extract

    def full(*_a: object, **_k: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "x" / "arf.json"))

    monkeypatch.setattr(extract, "_write_file", full)
    code, out, err = _run("unpack", [str(small_sample), "-o", str(tmp_path / "x")])
    _no_traceback(out, err)
    assert code == 2 and "no space left" in err and "free some space" in err
    assert not (tmp_path / "x").exists()  # extraction removed what it made


def test_a_bug_is_one_line_and_debug_shows_the_traceback(small_sample: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    import arfsec

    def broken(*_a: object, **_k: object) -> None:
        raise RuntimeError("boom")

    monkeypatch.setattr(arfsec, "validate_package", broken)  # the CLI calls the public name
    code, out, err = _run("validate", [str(small_sample)])
    _no_traceback(out, err)
    assert code == 1 and "internal error (RuntimeError: boom)" in err and "ARFSEC_DEBUG=1" in err
    code, out, err = _run("validate", [str(small_sample)], env={"ARFSEC_DEBUG": "1"})
    assert code == 1 and "Traceback" in err and "RuntimeError: boom" in err
    code, out, _ = _run("validate", [str(small_sample), "--json"])
    assert code == 1 and json.loads(out)["error"] == "internal"


def test_ctrl_c_says_nothing_was_changed(small_sample: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import arfsec

    def interrupted(*_a: object, **_k: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(arfsec, "validate_package", interrupted)
    code, out, err = _run("validate", [str(small_sample)])
    assert code == 130 and err.strip() == "interrupted: nothing was changed"
    code, out, _ = _run("validate", [str(small_sample), "--json"])
    assert code == 130 and json.loads(out)["error"] == "interrupted"


def test_usage_errors_under_json_are_json(small_sample: Path) -> None:
    code, out, _ = _run("validate", [str(small_sample), "--bogus", "--json"])
    assert code == 2
    report = json.loads(out)
    assert report == {"ok": False, "error": "usage", "message": report["message"], "exitCode": 2}
    assert "--bogus" in report["message"]


def test_short_help_and_version_json() -> None:
    assert "Exit codes:" in runner.invoke(app, ["-h"]).stdout
    assert "Usage: arf keys generate" in runner.invoke(app, ["keys", "generate", "-h"]).stdout
    res = runner.invoke(app, ["--version", "--json"])
    assert res.exit_code == 0 and json.loads(res.stdout)["ok"] is True


def test_a_plugin_command_fails_through_the_boundary(tmp_path: Path) -> None:
    if "registry" not in _leaves(app):
        import pytest as _pytest

        _pytest.skip("the registry plugin is not installed")
    code, out, err = _run("registry gc", ["--data", str(tmp_path / "nowhere"), "--json"])
    _no_traceback(out, err)
    report = json.loads(out)
    assert code == 2 and report["ok"] is False and "nowhere" in report["message"]
