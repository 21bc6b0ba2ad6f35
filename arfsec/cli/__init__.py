"""The `arf` command line: a thin client of the library.

Each command parses its options, calls one library function and renders the result. No
command catches errors: the root group (`_boundary.ArfGroup`) maps every failure to one
line (or one JSON object with `--json`) and the exit code of its family
(`arfsec.errors.EXIT_CODES`).

Start-up is part of the interface (PERF.md: 100 ms; docs/dependencies.md has the figures):

1. click directly, not typer (`_typed` keeps typer's spelling of options).
2. Command modules load on first use: `arf keys list` imports `security_cmds` (and
   `registry_cmds`, which adds `keys register`), nothing else; `COMMANDS` says which module
   holds which command, and `SUMMARIES` is the command list of `arf --help`, which therefore
   loads no command module. Each module imports the heavy parts of the library inside the
   command body.
3. Plugins (entry-point group `arfsec.cli`) are found by reading `entry_points.txt` files,
   without `importlib.metadata`, and only when a name is not built in or the commands are
   listed; a plugin module is imported only when its command runs.

`tests/cli/test_startup.py` pins, per command, the heavy modules it may import.
"""

from __future__ import annotations

import importlib
import os
import sys
from typing import Any

import click

from arfsec import __version__
from arfsec.cli._boundary import ArfGroup
from arfsec.cli._typed import App

__all__ = ["COMMANDS", "SUMMARIES", "app", "main"]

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
# command -> its line in `arf --help`, so listing the commands loads none of their modules (each is
# the first sentence of the command's help; tests/cli/test_startup.py checks it against them).
SUMMARIES: dict[str, str] = {
    "access": ("Who may see and download a package: requests for gated packages, approvals, visibility, "
               "maintainers and the allow list."),
    "animate": "Decode the stream, deform the mesh frame by frame, write the frames and a summary.",
    "auth-features": "Encrypted face/voice features and the user association check.",
    "cat": "Write one entry's bytes to stdout, reading nothing else of the package.",
    "convert": "Rewrite a package in the other container: the ARF document and every item byte for byte.",
    "export": "Export one asset/LOD as a glTF 2.0 binary, or (--profile libarf) as a package libarf reads.",
    "grant": "Grant files: the content keys you hold, encrypted at rest.",
    "import": "Convert a glTF/GLB/VRM model into an ARF package.",
    "info": "Versions (yanked ones marked), signers and their trust, licence summary, LODs and sizes.",
    "inspect": "Show assets, LODs, components, sizes, protection and warnings (reads only the index).",
    "keys": "Manage signing (ed25519, p256) and encryption (x25519) keys.",
    "licence": "Download licences: take one for a version, list, revoke.",
    "login": "Log in: check the token and the TUF root against the registry, then store both (sealed).",
    "logout": "Forget the stored token and trusted metadata of a registry.",
    "pack": "Pack a directory into a canonical, deterministic package (written atomically).",
    "policy": "Evaluate access policies (deny by default).",
    "protect": "Encrypt data items in place of their bytes and wrap their keys to recipients.",
    "publish": "Upload a signed package (resumable, chunked); the name and version are the signed ones.",
    "pull": "Download through the TUF-signed index, check length and hash, verify the signatures.",
    "record": "Record a live AAU stream (CONFIG, then samples) into the ISOBMFF form, fragment by fragment.",
    "recover": "Undo an interrupted in-place signing from its rollback journal.",
    "sample": "Write a sample humanoid: skinned body, 52 ARKit blendshapes, landmarks, textures, 2 LODs.",
    "scene": "Place an avatar in a glTF scene (MPEG_node_avatar) and find it again.",
    "schema": "Print the JSON Schema of the canonical ARF document (it is JSON already; --json wraps it).",
    "search": "Search package names and descriptions.",
    "sign": "Sign every entry of a package; signing a signed package adds a countersignature.",
    "stream": "Encode, dump and validate AAU animation streams.",
    "token": "API tokens of your registry account: create, list, revoke.",
    "tracks": "List, add and extract the animation tracks stored in a package.",
    "trust": "The public keys `arf verify` trusts (the trust store).",
    "unpack": "Extract every entry safely: nothing is ever written outside the target directory.",
    "unprotect": "Decrypt protected items with the keys you hold and write a clear package.",
    "user": "Registry accounts: create (admin), list, verify-age, signup.",
    "validate": "Check container, document, every data item and every LOD; list every problem.",
    "verify": "Verify container, signatures, manifest and every entry; report validity and trust apart.",
    "whoami": "Show the account the stored token belongs to.",
    "yank": "Yank a version (PEP 592): still downloadable by exact version, skipped otherwise.",
}
PLUGIN_GROUP = "arfsec.cli"


def _entry_points(group: str) -> dict[str, str]:
    """name -> `module:attr` of the installed entry points of `group`, read from each
    distribution's `entry_points.txt` (what `importlib.metadata` reads, at a fraction of its
    import cost)."""
    found: dict[str, str] = {}
    for base in sys.path:
        try:
            dists = [d.path for d in os.scandir(base or ".") if d.name.endswith((".dist-info", ".egg-info"))]
        except OSError:
            continue
        for dist in dists:
            try:
                # os.path, not pathlib: `arf --help` and `arf --version` do not import pathlib
                with open(os.path.join(dist, "entry_points.txt"), encoding="utf-8") as f:  # noqa: PTH118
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
        rows = [(n, SUMMARIES[n] if n in SUMMARIES else self.app.short_help(n))
                for n in sorted({*COMMANDS, *self.app.names()})]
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
