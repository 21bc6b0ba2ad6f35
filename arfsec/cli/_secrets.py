"""Passphrases for the CLI: a file, the environment, or a terminal, in that order.

1. `--passphrase-file FILE` (one line; over `Limits.max_passphrase_file` is refused).
2. `$ARFSEC_PASSPHRASE`.
3. A prompt that names the key, only when stdin is a terminal; three tries for an existing
   key. Without a terminal and without 1 or 2 the command fails at once (exit 6) naming
   both, as `gpg --batch` and cosign do, rather than block on a prompt nobody sees.

New passphrases (`keys generate`, `keys passwd`, grant files) are asked twice at a terminal
and must have at least `MIN_PASSPHRASE_LENGTH` characters.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from arfsec.cli import _typed as cli
from arfsec.errors import BadPassphrase, PassphraseRequired

__all__ = ["TRIES", "new_passphrase", "passphrase", "unlock"]

T = TypeVar("T")
TRIES = 3


def _interactive() -> bool:
    return sys.stdin.isatty()


def _required(what: str, option: str) -> PassphraseRequired:
    return PassphraseRequired(f"{what} needs a passphrase and there is no terminal to ask at: pass {option} FILE "
                              "or set ARFSEC_PASSPHRASE", option=option, variable="ARFSEC_PASSPHRASE")


def unlock(what: str, file: Path | None, attempt: Callable[[bytes], T], *,
           option: str = "--passphrase-file") -> T:
    """Run `attempt(passphrase)` with the passphrase of `what` (e.g. "key 'alice'").

    A wrong passphrase from a file or the environment fails at once; at a terminal the user
    gets `TRIES` tries before `BadPassphrase` is raised.
    """
    from arfsec.security import passphrase_from_sources

    given = passphrase_from_sources(file)
    if given is not None:
        return attempt(given)
    if not _interactive():
        raise _required(what, option)
    for remaining in range(TRIES - 1, -1, -1):
        value = cli.prompt(f"Passphrase for {what}", hide_input=True, err=True, default="",
                             show_default=False).encode("utf-8")
        try:
            if not value:
                raise BadPassphrase(f"empty passphrase for {what}")
            return attempt(value)
        except BadPassphrase:
            if not remaining:
                raise
            cli.echo(f"wrong passphrase; {remaining} {'tries' if remaining > 1 else 'try'} left", err=True)
    raise AssertionError("unreachable")


def passphrase(what: str, file: Path | None, *, prompt: str | None = None,
               option: str = "--passphrase-file") -> bytes:
    """The passphrase of `what` from 1 or 2, else one prompt at a terminal, else
    `PassphraseRequired` at once: for a secret that cannot be checked when it is typed (the one
    sealing a registry token is checked by unsealing, later)."""
    from arfsec.security import passphrase_from_sources

    given = passphrase_from_sources(file)
    if given is not None:
        return given
    if not _interactive():
        raise _required(what, option)
    typed: str = cli.prompt(prompt or f"Passphrase for {what}", hide_input=True, err=True)
    return typed.encode("utf-8")


def new_passphrase(what: str, file: Path | None, *, option: str = "--passphrase-file", use_env: bool = True) -> bytes:
    """A new passphrase for `what`, checked for length (asked twice at a terminal).

    `use_env=False` when `$ARFSEC_PASSPHRASE` already holds the old one (`keys passwd`).
    """
    from arfsec.security import check_new_passphrase, passphrase_from_sources

    value = passphrase_from_sources(file, None if use_env else {})
    if value is None:
        if not _interactive():
            raise _required(what, option)
        value = cli.prompt(f"New passphrase for {what}", hide_input=True, confirmation_prompt=True,
                             err=True).encode("utf-8")
    check_new_passphrase(value)
    return value
