"""The `arf` command line: a thin client of the library.

Each command parses its options, calls one library function and renders the result;
`ArfError` maps to exit codes (0 ok, 1 invalid input, 2 usage). Command modules import
the heavy parts of the library inside the command body, so `arf --help` stays fast.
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
)

app = typer.Typer(
    name="arf",
    help="arfsec: sign, protect, publish and animate MPEG ARF avatars (ISO/IEC 23090-39).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # Plain help text: rich markup would turn `did:key:` into an emoji.
    rich_markup_mode=None,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"arfsec {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
) -> None:
    """arfsec command line."""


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
