"""The one error boundary of `arf`: every failure ends here, as one line or one JSON object.

Like sigstore's `_cli.py`, no command catches errors itself. The root group's `invoke` runs
the whole command (parsing of the sub-command included), so commands added later (plugins,
new modules) are covered without a line of their own:

1. `ArfError` -> its message and advice on stderr (or one JSON object on stdout with
   `--json`), exit with the family's code (`arfsec.errors.EXIT_CODES`).
2. `OSError` -> the typed `PathError` it means (missing, a directory, no permission,
   read-only, disk full), naming the path and what to do; then as 1.
3. A click usage error under `--json` -> a JSON object with exit 2 (without `--json`, click
   prints its usual usage message).
4. Ctrl-C -> one line saying nothing was changed, exit 130 (every write is atomic or
   journalled, so an interrupted command leaves the previous files as they were).
5. Anything else is a bug: one line saying so, exit 1. `ARFSEC_DEBUG=1` shows the traceback
   for every failure, for developers.
"""

from __future__ import annotations

import errno
import os
import sys
from typing import Any

from click import Abort, Context
from click import exceptions as click_exceptions
from click.exceptions import Exit

from arfsec.cli._typed import _LazyGroup
from arfsec.errors import (
    ArfError,
    DocumentInvalid,
    ExitCode,
    NoSpace,
    PathError,
    PathIsDirectory,
    PathNotFound,
    PathNotPermitted,
)

__all__ = ["ArfGroup", "from_os_error", "report"]

DEBUG_ENV = "ARFSEC_DEBUG"


def _debug() -> bool:
    return os.environ.get(DEBUG_ENV, "") not in ("", "0")


def from_os_error(e: OSError) -> ArfError:
    """The typed error an `OSError` means, naming its path and what to do about it."""
    path = e.filename
    code = e.errno
    if path is None:  # raised with a message of its own (a plugin's, say): keep it as it is
        return PathError(e.strerror or str(e), errno=code)
    shown = os.fsdecode(path)
    if code == errno.ENOENT:
        from pathlib import Path  # only on this error path: `arf --help` does not import pathlib

        parent = str(Path(shown).absolute().parent)
        if parent and not Path(parent).is_dir():
            return PathNotFound(f"the folder {parent} does not exist: create it (mkdir -p {parent}) or choose "
                                "another path", path=parent)
        return PathNotFound(f"{shown} does not exist: check the path", path=shown)
    if code in (errno.EISDIR,):
        return PathIsDirectory(f"{shown} is a directory: give a file", path=shown)
    if code in (errno.ENOTDIR,):
        return PathIsDirectory(f"{shown}: a part of this path is a file, not a directory", path=shown)
    if code == errno.EROFS:
        return PathNotPermitted(f"{shown} is on a read-only file system: write somewhere else", path=shown)
    if code in (errno.EACCES, errno.EPERM):
        return PathNotPermitted(f"permission denied for {shown}: check its owner and mode, or choose another path",
                                path=shown)
    if code in (errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC)):
        return NoSpace(f"no space left writing {shown}: free some space and run the command again (nothing "
                       "was replaced)", path=shown)
    reason = e.strerror or str(e)
    return PathError(f"cannot use {shown}: {reason}", path=shown, errno=code)


def report(e: ArfError, as_json: bool) -> int:
    """Print `e` as the command's output mode asks; return its exit code."""
    from arfsec.cli._output import emit_json, err

    if as_json:
        emit_json({"ok": False, **e.to_dict(), "exitCode": e.exit_code})
    elif err.plain():  # not a terminal: the same words, without importing rich for one line
        lines = [f"error: {e.diagnostics()}"]
        if isinstance(e, DocumentInvalid):
            lines += [f"  - {p}" for p in e.problems[1:]]
        sys.stderr.write("\n".join(lines) + "\n")
    else:
        err.print(f"[bold red]error:[/] {e.diagnostics()}", markup=True, emoji=False)
        if isinstance(e, DocumentInvalid):
            for p in e.problems[1:]:
                err.print(f"  [red]-[/] {p}", markup=True, emoji=False)
    return e.exit_code


def _wants_json(args: list[str]) -> bool:
    return "--json" in args[: args.index("--")] if "--" in args else "--json" in args


class ArfGroup(_LazyGroup):
    """The root `arf` group: runs every command inside the boundary."""

    def invoke(self, ctx: Context) -> Any:
        as_json = bool(ctx.params.get("as_json")) or _wants_json([*ctx._protected_args, *ctx.args])
        try:
            return super().invoke(ctx)
        except Exit:
            raise
        except Abort:  # a prompt interrupted by Ctrl-C or Ctrl-D
            return self._interrupted(as_json)
        except click_exceptions.ClickException as e:
            if not as_json or isinstance(e, click_exceptions.NoArgsIsHelpError):
                raise
            from arfsec.cli._output import emit_json

            emit_json({"ok": False, "error": "usage", "message": e.format_message(), "exitCode": e.exit_code})
            raise Exit(e.exit_code) from None
        except ArfError as e:
            self._trace()
            raise Exit(report(e, as_json)) from None
        except OSError as e:
            if e.errno == errno.EPIPE:  # `arf cat ... | head`: the reader left; not an error of ours
                raise
            self._trace()
            raise Exit(report(from_os_error(e), as_json)) from None
        except KeyboardInterrupt:
            return self._interrupted(as_json)
        except Exception as e:
            self._trace()
            from arfsec.cli._output import emit_json, err

            message = (f"internal error ({type(e).__name__}: {e}); this is a bug in arfsec: please report it "
                       f"(set {DEBUG_ENV}=1 to see where)")
            if as_json:
                emit_json({"ok": False, "error": "internal", "message": message, "exitCode": 1})
            else:
                err.print(f"[bold red]error:[/] {message}", markup=True, emoji=False)
            raise Exit(1) from None

    def _trace(self) -> None:
        if _debug():
            import traceback

            traceback.print_exc(file=sys.stderr)

    def _interrupted(self, as_json: bool) -> Any:
        message = "interrupted: nothing was changed"
        if as_json:
            from arfsec.cli._output import emit_json

            emit_json({"ok": False, "error": "interrupted", "message": message, "exitCode": 130})
        else:
            sys.stderr.write(f"\n{message}\n")
        raise Exit(ExitCode.INTERRUPTED)
