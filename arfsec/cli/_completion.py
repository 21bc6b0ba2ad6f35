"""`arf --install-completion` and `--show-completion`: click's shell completion, installed as
typer installed it (a script file per shell, sourced from the shell's start-up file once).

The shell is `$SHELL`'s name (bash, zsh or fish). Completion itself runs through click: the
shell calls `arf` with `_ARF_COMPLETE=<shell>_complete`, and the lazy groups load only the
command modules the words typed so far name.
"""

from __future__ import annotations

import os
from pathlib import Path

import click
from click.shell_completion import get_completion_class

from arfsec.errors import UsageError

__all__ = ["install", "source"]

SHELLS = ("bash", "zsh", "fish")


def _shell() -> str:
    shell = Path(os.environ.get("SHELL", "")).name
    if shell not in SHELLS:
        raise UsageError(f"cannot tell the shell from $SHELL ({os.environ.get('SHELL', 'unset')!r}): completion "
                         f"is available for {', '.join(SHELLS)}; set SHELL to one of them")
    return shell


def _complete_var(prog: str) -> str:
    return f"_{prog.replace('-', '_').replace(' ', '_').upper()}_COMPLETE"


def source(command: click.Command, prog: str) -> str:
    """The completion script for the current shell."""
    cls = get_completion_class(_shell())
    assert cls is not None
    return cls(command, {}, prog, _complete_var(prog)).source()


def _append_once(rc: Path, line: str) -> None:
    text = rc.read_text() if rc.exists() else ""
    if line not in text:
        with rc.open("a") as f:
            f.write(("" if not text or text.endswith("\n") else "\n") + line + "\n")


def install(command: click.Command, prog: str) -> str:
    """Write the script where the shell finds it; say where and what to do next."""
    shell = _shell()
    script = source(command, prog)
    home = Path.home()
    if shell == "bash":
        target = home / ".bash_completions" / f"{prog}.sh"
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(script)
        _append_once(home / ".bashrc", f"source '{target}'")
    elif shell == "zsh":
        target = home / ".zfunc" / f"_{prog}"
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(script)
        _append_once(home / ".zshrc", "fpath+=~/.zfunc; autoload -Uz compinit; compinit")
    else:
        target = home / ".config" / "fish" / "completions" / f"{prog}.fish"
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(script)
    return f"{shell} completion installed in {target}; completion will take effect once you restart the terminal"
