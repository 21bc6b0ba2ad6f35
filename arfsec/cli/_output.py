"""Rendering shared by every command: JSON for scripts, rich for people, errors to stderr.

Kept free of numpy and the library's heavy modules so `arf --help` starts fast.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any, NoReturn

import typer

from arfsec.errors import ArfError, DocumentInvalid

if TYPE_CHECKING:
    from rich.console import Console


class _LazyConsole:
    """A rich `Console` made on first use: importing rich costs a third of `arf --help`
    (PERF.md target 8), and `--json` runs never print through it."""

    def __init__(self, **options: Any) -> None:
        self._options = options
        self._console: Console | None = None

    @property
    def console(self) -> Console:
        if self._console is None:
            from rich.console import Console

            self._console = Console(**self._options)
        return self._console

    def __getattr__(self, name: str) -> Any:
        return getattr(self.console, name)


# Piped output is for reading later: do not crop it to 80 columns.
out = _LazyConsole(highlight=False, soft_wrap=True, width=None if sys.stdout.isatty() else 160)
err = _LazyConsole(stderr=True, highlight=False, soft_wrap=True)


def emit_json(obj: Any) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, ensure_ascii=False, default=str) + "\n")


def fail(e: ArfError, as_json: bool) -> NoReturn:
    """Report an error the way the command's output mode asks, then exit with its code."""
    if as_json:
        emit_json({"ok": False, **e.to_dict()})
    else:
        err.print(f"[bold red]error:[/] {e.diagnostics()}", markup=True)
        if isinstance(e, DocumentInvalid):
            for p in e.problems[1:]:
                err.print(f"  [red]-[/] {p}", markup=True)
    raise typer.Exit(e.exit_code)


@contextmanager
def errors_handled(as_json: bool) -> Iterator[None]:
    try:
        yield
    except ArfError as e:
        fail(e, as_json)


@contextmanager
def progress(label: str, enabled: bool = True) -> Iterator[Any]:
    """A spinner with the current step on stderr; silent when not a terminal or with --json."""
    if not enabled or not err.is_terminal:
        yield lambda _msg: None
        return
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    with Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(),
                  console=err.console, transient=True) as p:
        task = p.add_task(label)
        yield lambda msg: p.update(task, description=f"{label}: {msg}")


def human_size(n: int) -> str:
    size = float(n)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if size < 1024 or unit == "GiB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1024
    return f"{n} B"
