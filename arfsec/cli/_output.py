"""Rendering shared by every command: JSON for scripts, rich for people (errors: `_boundary`).

Kept free of numpy and the library's heavy modules so `arf --help` starts fast.
"""

from __future__ import annotations

import json
import os
import re
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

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

    @property
    def is_terminal(self) -> bool:
        """Whether output goes to a terminal, without importing rich when it cannot tell more."""
        if self._console is not None or any(os.environ.get(v) for v in _RICH_TERMINAL_ENV):
            return bool(self.console.is_terminal)
        stream = sys.stderr if self._options.get("stderr") else sys.stdout
        try:
            return stream.isatty()
        except (AttributeError, ValueError):
            return False

    def plain(self) -> bool:
        """True when rich would print text as it is: not a terminal, no wrapping, no console yet."""
        return self._console is None and bool(self._options.get("soft_wrap")) and not self.is_terminal

    def print(self, *objects: Any, **options: Any) -> None:
        """rich's `print`; plain strings without markup, emoji codes or control characters are
        written directly when `plain()`, so a one-line answer does not import rich."""
        if self.plain() and set(options) <= {"emoji", "markup", "highlight"} \
                and all(type(o) is str for o in objects):
            text = " ".join(objects)
            if not (_CONTROL.search(text) or (options.get("markup", True) and "[" in text)
                    or (options.get("emoji", True) and _EMOJI_CODE.search(text))):
                stream = sys.stderr if self._options.get("stderr") else sys.stdout
                stream.write(text + "\n")
                return
        self.console.print(*objects, **options)


# Variables that make rich treat a stream as a terminal (or not) whatever isatty says.
_RICH_TERMINAL_ENV = ("FORCE_COLOR", "FORCE_TERMINAL", "TTY_COMPATIBLE", "TTY_INTERACTIVE", "JUPYTER_COLUMNS")
# What rich would change in a plain string: markup (`[`, unless markup=False), :emoji: codes
# (unless emoji=False: a time such as 14:17:05 looks like one), tabs and control characters.
_EMOJI_CODE = re.compile(r":[a-z0-9_+-]+:")
_CONTROL = re.compile(r"[\x00-\x09\x0b-\x1f\x7f]")


# Piped output is for reading later: do not crop it to 80 columns.
out = _LazyConsole(highlight=False, soft_wrap=True, width=None if sys.stdout.isatty() else 160)
err = _LazyConsole(stderr=True, highlight=False, soft_wrap=True)


_SNAKE = re.compile(r"[a-z][a-z0-9]*(?:_[a-z0-9]+)+")
# Members whose keys are data (the document's own members, a policy's facts, a schema),
# passed through as they are.
_VERBATIM = frozenset({"metadata", "policy", "schema", "license", "document"})


def camel_keys(obj: Any, *, verbatim: frozenset[str] = _VERBATIM) -> Any:
    """Every `snake_case` key as `camelCase` (the document's own style), one style for every command."""
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            key = k
            if isinstance(k, str) and _SNAKE.fullmatch(k):
                head, *rest = k.split("_")
                key = head + "".join(part[:1].upper() + part[1:] for part in rest)
            out[key] = v if k in verbatim else camel_keys(v, verbatim=verbatim)
        return out
    if isinstance(obj, list | tuple):
        return [camel_keys(v, verbatim=verbatim) for v in obj]
    return obj


def emit_json(obj: Any, *, camel: bool = True) -> None:
    """One JSON value on stdout. `camel=False` for documents whose keys are data (units, schema)."""
    value = camel_keys(obj) if camel else obj
    sys.stdout.write(json.dumps(value, indent=2, ensure_ascii=False, default=str) + "\n")


def bytes_read() -> int | None:
    """Bytes this process has read so far (Linux `/proc/self/io` rchar), or None elsewhere.

    Progress is measured, not guessed: every reader in arfsec reads with `read`/`readinto`, so
    the count grows with the work whatever command runs, without a callback in the library.
    """
    try:
        with open("/proc/self/io", "rb") as f:
            for line in f:
                if line.startswith(b"rchar:"):
                    return int(line.split()[1])
    except (OSError, ValueError):
        return None
    return None


@contextmanager
def progress(label: str, enabled: bool = True, *, total: int | None = None) -> Iterator[Any]:
    """Progress on stderr, only at a terminal and never with --json.

    With `total` (the bytes the command will read: the package, the model, the directory),
    a bar with bytes done, rate and time left, fed by `bytes_read()`; without it, a spinner
    with the current step. Yields a function that sets the step's description.
    """
    if not enabled or not err.is_terminal:
        yield lambda _msg: None
        return
    import threading

    from rich.progress import (
        BarColumn,
        DownloadColumn,
        Progress,
        SpinnerColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
        TransferSpeedColumn,
    )

    start = bytes_read()
    if total is None or start is None or total <= 0:
        with Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(),
                      console=err.console, transient=True) as p:
            task = p.add_task(label)
            yield lambda msg: p.update(task, description=f"{label}: {msg}")
        return
    done = threading.Event()
    with Progress(TextColumn("{task.description}"), BarColumn(), DownloadColumn(), TransferSpeedColumn(),
                  TimeRemainingColumn(), console=err.console, transient=True) as p:
        task = p.add_task(label, total=total)

        def poll() -> None:
            while not done.wait(0.1):
                now = bytes_read()
                if now is not None:
                    p.update(task, completed=min(total, now - start))

        watcher = threading.Thread(target=poll, name="arf-progress", daemon=True)
        watcher.start()
        try:
            yield lambda msg: p.update(task, description=f"{label}: {msg}")
        finally:
            done.set()
            watcher.join()


def size_of(path: Any) -> int | None:
    """Bytes in a file, or in every file under a directory; None when unknown (a URL)."""
    from pathlib import Path

    p = Path(path)
    try:
        if p.is_dir():
            return sum(f.stat().st_size for f in p.rglob("*") if f.is_file() and not f.is_symlink())
        return p.stat().st_size
    except (OSError, ValueError):
        return None


def human_size(n: int) -> str:
    size = float(n)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if size < 1024 or unit == "GiB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1024
    return f"{n} B"


