"""Start-up: the modules each command imports (issue 15 item 1), pinned per command, not timed.

A command that does not need pydantic, numpy or cryptography must not import them, nor typer
(the CLI runs on click; docs/dependencies.md), nor rich for a line of plain output, nor a
command module it does not run. Each row runs `arf` in a fresh interpreter and lists what is
in `sys.modules` afterwards. The speed itself is measured by benchmarks/bench_startup.py.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from arfsec.cli import COMMANDS, _entry_points
from arfsec.cli._typed import App

HEAVY = ("typer", "pydantic", "numpy", "scipy", "numba", "cryptography", "rich", "httpx", "tuf",
         "importlib.metadata", "arfsec.model", "arfsec.security.keystore")
CMD_MODULES = sorted({m for ms in COMMANDS.values() for m in ms})
ALL = frozenset(CMD_MODULES)

_DRIVER = r"""
import json, sys
heavy, out = json.loads(sys.argv[1]), sys.argv[2]
sys.argv = ["arf", *sys.argv[3:]]
try:
    from arfsec.cli import main
    main()
except SystemExit:
    pass
with open(out, "w") as f:
    json.dump({"heavy": [m for m in heavy if m in sys.modules],
               "commands": sorted(m.rsplit(".", 1)[1] for m in sys.modules
                                  if m.startswith("arfsec.cli.") and m.rsplit(".", 1)[1] in CMDS)}, f)
"""

# argv -> (the heavy modules it may import, the command modules it may import)
BUDGET: list[tuple[tuple[str, ...], frozenset[str], frozenset[str]]] = [
    (("--help",), frozenset(), ALL),  # the list of commands reads every module's docstrings
    (("--version",), frozenset(), frozenset()),
    (("verify", "--help"), frozenset(), frozenset({"security_cmds"})),
    (("keys", "-h"), frozenset(), frozenset({"security_cmds", "registry_cmds"})),
    (("stream", "dump", "-h"), frozenset(), frozenset({"stream_cmds"})),
    (("policy", "show-default"), frozenset(), frozenset({"policy_cmds"})),
    (("validate", "{missing}"), frozenset(), frozenset({"package_cmds"})),  # a path mistake costs nothing
    (("keys", "generate", "k"), frozenset({"cryptography", "arfsec.security.keystore"}),
     frozenset({"security_cmds", "registry_cmds"})),  # no passphrase, no terminal: exit 6
    # the key files are parsed for their key ids: cryptography, nothing else
    (("keys", "list"), frozenset({"cryptography", "arfsec.security.keystore"}),
     frozenset({"security_cmds", "registry_cmds"})),
    (("trust", "list"), frozenset({"cryptography", "arfsec.security.keystore"}), frozenset({"trust_cmds"})),
    # the JSON Schema is pydantic's (pydantic imports importlib.metadata)
    (("schema",), frozenset({"pydantic", "arfsec.model", "importlib.metadata"}), frozenset({"package_cmds"})),
]


def _run(argv: tuple[str, ...], tmp_path: Path) -> dict[str, list[str]]:
    out = tmp_path / "modules.json"
    driver = _DRIVER.replace("CMDS", repr(CMD_MODULES))
    argv = tuple(a.format(missing=tmp_path / "missing.arf") for a in argv)
    env = {**os.environ, "ARFSEC_HOME": str(tmp_path / "home")}
    for var in ("ARFSEC_PASSPHRASE", "FORCE_COLOR", "FORCE_TERMINAL", "TTY_COMPATIBLE", "ARFSEC_DEBUG"):
        env.pop(var, None)
    subprocess.run([sys.executable, "-c", driver, json.dumps(HEAVY), str(out), *argv], env=env,
                   stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   check=False, timeout=120)
    result: dict[str, list[str]] = json.loads(out.read_text())
    return result


@pytest.mark.parametrize(("argv", "heavy", "modules"), BUDGET, ids=[" ".join(r[0]) for r in BUDGET])
def test_import_budget(argv: tuple[str, ...], heavy: frozenset[str], modules: frozenset[str],
                       tmp_path: Path) -> None:
    got = _run(argv, tmp_path)
    assert set(got["heavy"]) <= heavy, f"arf {' '.join(argv)} imports {sorted(set(got['heavy']) - heavy)}"
    assert set(got["commands"]) <= modules, f"arf {' '.join(argv)} loads {sorted(set(got['commands']) - modules)}"


def test_the_budget_check_can_fail(tmp_path: Path) -> None:
    """`inspect` needs the document model: the same check reports it."""
    from arfsec import SampleOptions, generate_sample

    pkg = tmp_path / "a.arf"
    generate_sample(pkg, SampleOptions(vertices=300))
    got = _run(("inspect", str(pkg)), tmp_path)
    assert "pydantic" in got["heavy"] and got["commands"] == ["package_cmds"]


def test_the_command_table_is_what_the_modules_register() -> None:
    """`COMMANDS` (which module to import for a name) against each module's `register`."""
    import importlib

    registered: dict[str, set[str]] = {}
    for module in CMD_MODULES:
        app = App("arf")
        importlib.import_module(f"arfsec.cli.{module}").register(app)
        for name in app.names():
            registered.setdefault(name, set()).add(module)
    for name, modules in registered.items():
        assert name in COMMANDS and modules <= set(COMMANDS[name]), name
    assert set(registered) == set(COMMANDS)
    from arfsec.cli.security_cmds import keys_app

    assert "register" in keys_app.commands  # registry_cmds completes `keys` (COMMANDS["keys"] names both)


def test_plugins_are_found_without_importlib_metadata() -> None:
    from importlib.metadata import entry_points

    expected = {ep.name: ep.value for ep in entry_points(group="arfsec.cli")}
    assert _entry_points("arfsec.cli") == expected


def test_completion_install_show_and_complete(tmp_path: Path) -> None:
    arf = str(Path(sys.executable).parent / "arf")
    env = {**os.environ, "HOME": str(tmp_path), "SHELL": "/bin/bash"}
    shown = subprocess.run([arf, "--show-completion"], env=env, capture_output=True, text=True, check=True)
    assert "_ARF_COMPLETE" in shown.stdout and "complete" in shown.stdout
    done = subprocess.run([arf, "--install-completion"], env=env, capture_output=True, text=True, check=True)
    script = tmp_path / ".bash_completions" / "arf.sh"
    assert str(script) in done.stdout and script.read_text().strip() == shown.stdout.strip()
    assert f"source '{script}'" in (tmp_path / ".bashrc").read_text()
    subprocess.run([arf, "--install-completion"], env=env, capture_output=True, check=True)
    assert (tmp_path / ".bashrc").read_text().count("source") == 1  # installed once
    words = subprocess.run([arf], env={**env, "_ARF_COMPLETE": "bash_complete", "COMP_WORDS": "arf keys li",
                                       "COMP_CWORD": "2"}, capture_output=True, text=True, check=False)
    assert words.stdout.split() == ["plain,list"]  # click's bash protocol: type,value per line
    bad = subprocess.run([arf, "--install-completion", "--json"], env={**env, "SHELL": "/bin/tcsh"},
                         capture_output=True, text=True, check=False)
    assert bad.returncode == 2 and json.loads(bad.stdout)["error"] == "usage"


def test_listing_keys_prints_plain_lines_without_rich(tmp_path: Path) -> None:
    """A key's line holds its creation time (14:17:05 looks like an :emoji: code to rich): with
    emoji off, it is still plain text, written without importing rich."""
    import datetime as dt

    from arfsec.security import Keystore, TrustStore
    from keys_test.generate import test_key

    home = tmp_path / "home"
    Keystore(home, scrypt_n=2**10).add("alice", test_key("alice-ed25519"), passphrase=b"correct horse battery",
                                       now=dt.datetime(2026, 12, 17, 14, 17, 5, tzinfo=dt.UTC))
    TrustStore(home / "trust").add(test_key("bob-p256").public_key, name="bob")
    assert [k.name for k in Keystore(home).list()] == ["alice"] and len(TrustStore(home / "trust").entries()) == 1
    for argv in (("keys", "list"), ("trust", "list")):
        got = _run(argv, tmp_path)
        assert "rich" not in got["heavy"], f"arf {' '.join(argv)} imports rich for plain lines"
