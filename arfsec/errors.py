"""One error tree for arfsec, split by who is at fault.

Callers catch `ArfError` once; the CLI maps each family to an exit code. Every error says
*where* the problem is (JSON path, entry name, byte offset or limit name) so that a user
can find it without a debugger.

```
ArfError                         root; .diagnostics() gives advice for humans
├── MalformedError               the input is broken or hostile (exit 1)
│   ├── JsonError                  strict JSON: duplicate key, NaN, number range (.position)
│   ├── DocumentInvalid            ARF document rules (.problems: list of Problem)
│   ├── ContainerError             zip structure (.entry, .offset)
│   │   ├── UnsafePath               absolute, `..`, backslash, drive, control characters
│   │   ├── NameCollision            duplicate names, case-fold or NFC collisions
│   │   ├── OverlappingEntries       two entries share bytes (zip bomb construction)
│   │   ├── HeaderMismatch           local header disagrees with the central directory
│   │   ├── StrayBytes               bytes before the first header, between entries, after EOCD
│   │   ├── UnsupportedEntry         method, encryption flag, symlink or device entry
│   │   ├── CorruptEntry             CRC or size mismatch while reading
│   │   └── EntryNotFound            a name the container does not hold
│   ├── TensorError                dense/sparse tensor payloads
│   ├── GltfError                  glTF / GLB structure and accessors
│   └── StreamError                AAU animation stream (.offset)
├── LimitExceeded                a configured bound was hit (.limit, .value, .maximum; exit 1)
│                                also a MalformedError: outside input asked for too much
└── UsageError                   the caller asked for something impossible (exit 2)
```

API misuse (wrong argument types) raises the built-in `TypeError`/`ValueError`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = [
    "ArfError",
    "ContainerError",
    "CorruptEntry",
    "DocumentInvalid",
    "EntryNotFound",
    "GltfError",
    "HeaderMismatch",
    "JsonError",
    "LimitExceeded",
    "MalformedError",
    "NameCollision",
    "OverlappingEntries",
    "Problem",
    "StrayBytes",
    "StreamError",
    "TensorError",
    "UnsafePath",
    "UnsupportedEntry",
    "UsageError",
]


class ArfError(Exception):
    """Root of every error arfsec raises on purpose."""

    #: Stable machine-readable code, used in `--json` output.
    code = "arf_error"
    #: CLI exit status for this family.
    exit_code = 1

    def __init__(self, message: str, **context: Any) -> None:
        super().__init__(message)
        self.message = message
        self.context = {k: v for k, v in context.items() if v is not None}

    def diagnostics(self) -> str:
        """A human-oriented explanation; subclasses add advice."""
        return self.message

    def to_dict(self) -> dict[str, Any]:
        return {"error": self.code, "message": self.message, **self.context}

    def __str__(self) -> str:
        return self.message


class MalformedError(ArfError):
    """Input that is broken or hostile: refuse it, never repair it silently."""

    code = "malformed"


class UsageError(ArfError):
    """The request itself cannot be carried out (missing file, bad option combination)."""

    code = "usage"
    exit_code = 2


class LimitExceeded(MalformedError):
    """A configured bound was hit before the work was done."""

    code = "limit_exceeded"

    def __init__(
        self, limit: str, value: int | float, maximum: int | float, where: str | None = None
    ) -> None:
        at = f" at {where}" if where else ""
        super().__init__(
            f"limit {limit} exceeded{at}: {value} > {maximum}",
            limit=limit,
            value=value,
            maximum=maximum,
            where=where,
        )
        self.limit = limit
        self.value = value
        self.maximum = maximum

    def diagnostics(self) -> str:
        return f"{self.message}. Raise the limit in arfsec.Limits only for input you trust."


class JsonError(MalformedError):
    """Strict JSON parsing failed; `position` is a 0-based character offset."""

    code = "json"

    def __init__(self, message: str, position: int, line: int, column: int) -> None:
        super().__init__(
            f"{message} at line {line} column {column} (char {position})",
            position=position,
            line=line,
            column=column,
        )
        self.position = position
        self.line = line
        self.column = column


@dataclass(frozen=True)
class Problem:
    """One finding of document validation, located by its JSON path."""

    path: str
    message: str
    severity: str = "error"  # "error" or "warning"
    code: str = "invalid"

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"

    def to_dict(self) -> dict[str, str]:
        return {
            "path": self.path,
            "message": self.message,
            "severity": self.severity,
            "code": self.code,
        }


class DocumentInvalid(MalformedError):
    """The ARF document breaks one or more rules; every problem is listed."""

    code = "document_invalid"

    def __init__(self, problems: list[Problem], warnings: list[Problem] | None = None) -> None:
        first = problems[0] if problems else Problem("$", "invalid document")
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        super().__init__(f"invalid ARF document: {first}{more}")
        self.problems = problems
        self.warnings = warnings or []

    def to_dict(self) -> dict[str, Any]:
        return {
            "error": self.code,
            "message": self.message,
            "problems": [p.to_dict() for p in self.problems],
        }


class ContainerError(MalformedError):
    """The zip container is malformed or hostile."""

    code = "container"

    def __init__(self, message: str, *, entry: str | None = None, offset: int | None = None):
        where = []
        if entry is not None:
            where.append(f"entry {entry!r}")
        if offset is not None:
            where.append(f"byte offset {offset}")
        suffix = f" ({', '.join(where)})" if where else ""
        super().__init__(f"{message}{suffix}", entry=entry, offset=offset)
        self.entry = entry
        self.offset = offset


class UnsafePath(ContainerError):
    code = "unsafe_path"


class NameCollision(ContainerError):
    code = "name_collision"


class OverlappingEntries(ContainerError):
    code = "overlapping_entries"


class HeaderMismatch(ContainerError):
    code = "header_mismatch"


class StrayBytes(ContainerError):
    code = "stray_bytes"


class UnsupportedEntry(ContainerError):
    code = "unsupported_entry"


class CorruptEntry(ContainerError):
    code = "corrupt_entry"


class EntryNotFound(ContainerError):
    code = "entry_not_found"


class TensorError(MalformedError):
    """A dense or sparse tensor payload does not match its header."""

    code = "tensor"


class GltfError(MalformedError):
    """A glTF/GLB document or one of its accessors is malformed."""

    code = "gltf"


class StreamError(MalformedError):
    """An AAU animation stream is malformed; `offset` is the byte offset of the problem."""

    code = "stream"

    def __init__(self, message: str, *, offset: int, unit: int | None = None) -> None:
        where = f" (unit {unit})" if unit is not None else ""
        super().__init__(f"{message} at byte offset {offset}{where}", offset=offset, unit=unit)
        self.offset = offset
        self.unit = unit
