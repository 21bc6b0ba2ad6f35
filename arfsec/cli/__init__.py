"""The `arf` command line: a thin client of the library.

Each command parses its options, calls one library function and renders the result. No
command catches errors: the root group (`_boundary.ArfGroup`) maps every failure to one
line (or one JSON object with `--json`) and the exit code of its family
(`arfsec.errors.EXIT_CODES`). Command modules import the heavy parts of the library inside
the command body, so `arf --help` stays fast.
"""

from __future__ import annotations

import typer

from arfsec import __version__
from arfsec.cli import (
    animate_cmds,
    convert_cmds,
    exchange_cmds,
    package_cmds,
    policy_cmds,
    protect_cmds,
    registry_cmds,
    sample_cmd,
    security_cmds,
    stream_cmds,
    trust_cmds,
)
from arfsec.cli._boundary import ArfGroup

_EPILOG = ("Exit codes: 0 ok; 1 invalid or malformed input; 2 usage (or a path that cannot be used); "
           "3 valid but untrusted / no match; 4 integrity failure of a signed package; 5 denied by policy; "
           "6 credentials (passphrase, unknown key); 7 busy or interrupted (arf recover); 130 Ctrl-C. "
           "Passphrases: --passphrase-file FILE or $ARFSEC_PASSPHRASE, else a prompt at a terminal. "
           "ARFSEC_DEBUG=1 shows tracebacks.")

app = typer.Typer(
    name="arf",
    cls=ArfGroup,
    help="arfsec: sign, protect, publish and animate MPEG ARF avatars (ISO/IEC 23090-39).",
    epilog=_EPILOG,
    no_args_is_help=True,
    invoke_without_command=True,
    context_settings={"help_option_names": ["-h", "--help"]},
    add_completion=True,
    pretty_exceptions_enable=False,
    # Plain help text: rich markup would turn `did:key:` into an emoji.
    rich_markup_mode=None,
)


@app.callback()
def _root(
    ctx: typer.Context,
    version: bool = typer.Option(False, "--version", help="Print the version."),
    as_json: bool = typer.Option(False, "--json", help="With --version: print it as JSON."),
) -> None:
    """arfsec command line."""
    if version:
        if as_json:
            from arfsec.cli._output import emit_json

            emit_json({"ok": True, "version": __version__})
        else:
            typer.echo(f"arfsec {__version__}")
        raise typer.Exit(0)
    if ctx.invoked_subcommand is None:
        typer.echo(ctx.get_help())
        raise typer.Exit(2)


package_cmds.register(app)
exchange_cmds.register(app)
sample_cmd.register(app)
animate_cmds.register(app)
stream_cmds.register(app)
security_cmds.register(app)
policy_cmds.register(app)
protect_cmds.register(app)
registry_cmds.register(app)
convert_cmds.register(app)
trust_cmds.register(app)


def _load_plugins() -> None:
    """Commands from other distributions (entry-point group `arfsec.cli`, each a
    `register(app)`): the registry server adds `arf registry`. arfsec never imports them itself;
    a plugin that fails to load is reported and skipped, never fatal to `arf`."""
    from importlib.metadata import entry_points

    for ep in entry_points(group="arfsec.cli"):
        try:
            ep.load()(app)
        except Exception as e:  # a broken plugin must not take the whole CLI down
            import sys

            print(f"warning: arf plugin {ep.name!r} could not be loaded: {e}", file=sys.stderr)


_load_plugins()


def main() -> None:
    app()
