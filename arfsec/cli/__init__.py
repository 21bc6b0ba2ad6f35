"""The `arf` command line: a thin client of the library.

Each command parses its options, calls one library function and renders the result. No
command catches errors: the root group (`_boundary.ArfGroup`) maps every failure to one
line (or one JSON object with `--json`) and the exit code of its family
(`arfsec.errors.EXIT_CODES`).

Start-up is part of the interface (PERF.md: 100 ms; docs/dependencies.md has the figures):

1. click directly, not typer (`_typed` keeps typer's spelling of options).
2. Command modules load on first use: `arf keys list` imports `security_cmds` (and
   `registry_cmds`, which adds `keys register`), nothing else; `COMMANDS` says which module
   holds which command. Each module imports the heavy parts of the library inside the
   command body.
3. Plugins (entry-point group `arfsec.cli`) are found by reading `entry_points.txt` files,
   without `importlib.metadata`, and only when a name is not built in or the commands are
   listed; a plugin module is imported only when its command runs.

`tests/cli/test_startup.py` pins, per command, the heavy modules it may import.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from typing import Any

import click

from arfsec import __version__
from arfsec.cli._boundary import ArfGroup
from arfsec.cli._typed import App

__all__ = ["COMMANDS", "app", "main"]

_EPILOG = ("Exit codes: 0 ok; 1 invalid or malformed input; 2 usage (or a path that cannot be used); "
           "3 valid but untrusted / no match; 4 integrity failure of a signed package; 5 denied by policy; "
           "6 credentials (passphrase, unknown key, a refused token); 7 busy or interrupted (arf recover); "
           "130 Ctrl-C. Passphrases: --passphrase-file FILE or $ARFSEC_PASSPHRASE, else a prompt at a terminal. "
           "ARFSEC_DEBUG=1 shows tracebacks.")

# command -> the modules (arfsec.cli.<name>) that register it; `keys` is completed by the registry
# client's `keys register`. tests/cli/test_startup.py checks this against what the modules register.
COMMANDS: dict[str, tuple[str, ...]] = {
    **dict.fromkeys(("inspect", "validate", "pack", "unpack", "cat", "recover", "schema"), ("package_cmds",)),
    **dict.fromkeys(("import", "export", "scene"), ("exchange_cmds",)),
    "sample": ("sample_cmd",),
    "animate": ("animate_cmds",),
    **dict.fromkeys(("stream", "tracks"), ("stream_cmds",)),
    "keys": ("security_cmds", "registry_cmds"),
    **dict.fromkeys(("sign", "verify", "auth-features"), ("security_cmds",)),
    "policy": ("policy_cmds",),
    **dict.fromkeys(("protect", "unprotect", "grant"), ("protect_cmds",)),
    **dict.fromkeys(("login", "logout", "whoami", "publish", "pull", "search", "info", "yank",
                     "user", "token", "access", "licence"),
                    ("registry_cmds", "security_cmds")),
    "convert": ("convert_cmds",),
    "record": ("convert_cmds",),
    "trust": ("trust_cmds",),
}
PLUGIN_GROUP = "arfsec.cli"


def _entry_points(group: str) -> dict[str, str]:
    """name -> `module:attr` of the installed entry points of `group`, read from each
    distribution's `entry_points.txt` (what `importlib.metadata` reads, at a fraction of its
    import cost)."""
    found: dict[str, str] = {}
    for base in sys.path:
        try:
            dists = [d for d in Path(base or ".").iterdir() if d.name.endswith((".dist-info", ".egg-info"))]
        except OSError:
            continue
        for dist in dists:
            try:
                with (dist / "entry_points.txt").open(encoding="utf-8") as f:
                    text = f.read(64 * 1024)
            except OSError:
                continue
            section = None
            for raw in text.splitlines():
                line = raw.strip()
                if line.startswith("[") and line.endswith("]"):
                    section = line[1:-1].strip()
                elif section == group and "=" in line and not line.startswith(("#", ";")):
                    name, _, value = line.partition("=")
                    found.setdefault(name.strip(), value.strip())
    return found


class _Root(ArfGroup):
    """The root group: built-in commands from `COMMANDS`, then plugins, each loaded on first use."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._loaded: set[str] = set()
        self._plugins: dict[str, str] | None = None

    def _load(self, module: str) -> None:
        if module not in self._loaded:
            self._loaded.add(module)
            importlib.import_module(f"arfsec.cli.{module}").register(self.app)

    def plugins(self) -> dict[str, str]:
        if self._plugins is None:
            self._plugins = {n: v for n, v in _entry_points(PLUGIN_GROUP).items() if n not in COMMANDS}
        return self._plugins

    def _load_plugin(self, name: str) -> None:
        value = self.plugins().get(name)
        if value is None or f"plugin:{name}" in self._loaded:
            return
        self._loaded.add(f"plugin:{name}")
        module, _, attr = value.partition(":")
        try:
            register = importlib.import_module(module.strip())
            for part in attr.strip().split("."):
                register = getattr(register, part)
            register(self.app)  # type: ignore[operator]
        except Exception as e:  # a broken plugin must not take the whole CLI down
            print(f"warning: arf plugin {name!r} could not be loaded: {e}", file=sys.stderr)

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*COMMANDS, *self.plugins(), *self.app.names()})

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in COMMANDS:
            for module in COMMANDS[cmd_name]:
                self._load(module)
        elif cmd_name not in self.commands:
            self._load_plugin(cmd_name)
        return super().get_command(ctx, cmd_name)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        for modules in COMMANDS.values():  # their docstrings are the list; no command is built
            for module in modules:
                self._load(module)
        rows = [(n, self.app.short_help(n)) for n in sorted({*COMMANDS, *self.app.names()})]
        rows += [(n, f"(plugin {v}; arf {n} -h)") for n, v in sorted(self.plugins().items())
                 if n not in self.app.names()]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


def _print_version(ctx: click.Context, as_json: bool) -> None:
    if as_json:
        from arfsec.cli._output import emit_json

        emit_json({"ok": True, "version": __version__})
    else:
        click.echo(f"arfsec {__version__}")


def _root(version: bool, as_json: bool, install_completion: bool, show_completion: bool) -> None:
    ctx = click.get_current_context()
    if install_completion or show_completion:
        from arfsec.cli._completion import install, source

        if show_completion:
            click.echo(source(ctx.command, ctx.info_name or "arf"))
        else:
            click.echo(install(ctx.command, ctx.info_name or "arf"))
        ctx.exit(0)
    if version:
        _print_version(ctx, as_json)
        ctx.exit(0)
    if ctx.invoked_subcommand is None:
        click.echo(ctx.get_help())
        ctx.exit(2)


app = _Root(
    "arf",
    App("arf"),
    help="arfsec: sign, protect, publish and animate MPEG ARF avatars (ISO/IEC 23090-39).",
    epilog=_EPILOG,
    no_args_is_help=True,
    invoke_without_command=True,
    context_settings={"help_option_names": ["-h", "--help"]},
    callback=_root,
    params=[
        click.Option(["--version"], is_flag=True, help="Print the version."),
        click.Option(["--json", "as_json"], is_flag=True, help="With --version: print it as JSON."),
        click.Option(["--install-completion"], is_flag=True, help="Install completion for the current shell."),
        click.Option(["--show-completion"], is_flag=True,
                     help="Show completion for the current shell, to copy it or customise the installation."),
    ],
)


def main() -> None:
    app(prog_name="arf")
