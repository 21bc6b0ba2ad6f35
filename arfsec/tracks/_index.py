"""Named sequences: `animations/index.json` ({name, uri, start, end} tick ranges)."""


from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from arfsec._internal import strictjson
from arfsec.errors import ArfError, MalformedError, Problem, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.model import Mode
from arfsec.package import STREAM_INDEX, Package
from arfsec.stream import layout
from arfsec.tracks._names import _INDEX_KEYS, _MAX_SEQUENCE_NAME


# --- named sequences (animations/index.json) --------------------------------------------------
@dataclass(frozen=True)
class NamedSequence:
    """An inclusive tick range `[start, end]` of one track, in its CONFIG timescale."""

    name: str
    uri: str
    start: int
    end: int
    #: Members arfsec does not define, kept so a rewrite does not lose them.
    extra: Mapping[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "uri": self.uri, "start": self.start, "end": self.end, **self.extra}


def _tick(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= layout.MAX_TIMESTAMP


def _shape_problems(obj: Any, mode: Mode) -> tuple[list[tuple[int, NamedSequence]], list[Problem]]:
    """Structure of index.json: an array of `{name, uri, start, end}` objects.

    Returns the well-formed sequences with their positions in the array, and the problems.
    """
    if not isinstance(obj, list):
        return [], [Problem(STREAM_INDEX, "must be a JSON array of {name, uri, start, end} objects", "error",
                            "index_invalid")]
    seqs: list[tuple[int, NamedSequence]] = []
    problems: list[Problem] = []
    for i, e in enumerate(obj):
        found = _entry_problems(f"{STREAM_INDEX}[{i}]", e, mode)
        problems += found
        if not any(p.severity == "error" for p in found):
            extra = {k: v for k, v in e.items() if k not in _INDEX_KEYS}
            seqs.append((i, NamedSequence(e["name"], e["uri"], e["start"], e["end"], extra)))
    return seqs, problems


def _entry_problems(path: str, e: Any, mode: Mode) -> list[Problem]:
    if not isinstance(e, dict):
        return [Problem(path, "must be an object", "error", "index_invalid")]
    problems = [Problem(f"{path}.{k}", f"required member {k!r} is missing", "error", "index_invalid")
                for k in _INDEX_KEYS if k not in e]
    if "name" in e and not _sequence_name(e["name"]):
        problems.append(Problem(f"{path}.name", f"must be a string of 1..{_MAX_SEQUENCE_NAME} characters",
                                "error", "index_invalid"))
    if "uri" in e and not isinstance(e["uri"], str):
        problems.append(Problem(f"{path}.uri", "must be a string", "error", "index_invalid"))
    for k in ("start", "end"):
        if k in e and not _tick(e[k]):
            problems.append(Problem(f"{path}.{k}", f"must be an integer tick in 0..{layout.MAX_TIMESTAMP}",
                                    "error", "index_invalid"))
    extra = sorted(k for k in e if k not in _INDEX_KEYS)
    if extra:
        severity = "error" if mode == "strict" else "warning"
        problems.append(Problem(path, f"unknown members {extra}", severity, "index_unknown_member"))
    return problems


def _sequence_name(value: Any) -> bool:
    return isinstance(value, str) and 0 < len(value) <= _MAX_SEQUENCE_NAME


def _sequence_problems(
    seqs: Sequence[NamedSequence],
    ranges: Mapping[str, tuple[int | None, int | None] | None] | None,
    path_of: Callable[[int], str],
) -> list[Problem]:
    """Semantics: unique (uri, name), start <= end, a known track, inside its sample timestamps.

    `ranges` maps each track uri to its (first, last) sample timestamps, or to None when the track
    could not be decoded (its own error is reported; its ranges are not checked).
    """
    problems: list[Problem] = []
    seen: set[tuple[str, str]] = set()
    for i, s in enumerate(seqs):
        path = path_of(i)
        if (s.uri, s.name) in seen:
            problems.append(Problem(path, f"sequence {s.name!r} of {s.uri} is listed twice", "error",
                                    "index_duplicate"))
        seen.add((s.uri, s.name))
        if s.start > s.end:
            problems.append(Problem(path, f"sequence {s.name!r} starts at {s.start}, after its end {s.end}",
                                    "error", "index_range"))
        if ranges is None:
            continue
        if s.uri not in ranges:
            problems.append(Problem(f"{path}.uri", f"{s.uri!r} is not a track of the package", "error",
                                    "index_unknown_uri"))
            continue
        span = ranges[s.uri]
        if span is None:
            continue
        first, last = span
        if first is None or last is None:
            problems.append(Problem(path, f"sequence {s.name!r}: track {s.uri} has no samples", "error",
                                    "index_range"))
        elif s.start < first or s.end > last:
            problems.append(Problem(path, f"sequence {s.name!r} [{s.start}, {s.end}] is outside the samples of "
                                    f"{s.uri}, [{first}, {last}]", "error", "index_range"))
    return problems


def check_index(
    raw: bytes,
    ranges: Mapping[str, tuple[int | None, int | None] | None] | None = None,
    *,
    mode: Mode = "strict",
    limits: Limits = DEFAULT_LIMITS,
) -> tuple[list[NamedSequence], list[Problem]]:
    """Parse `animations/index.json` and list every problem (strict I-JSON, shape, semantics).

    Args:
        ranges: track uri -> (first, last) sample timestamps; None checks shape only.
        mode: unknown members are errors in strict mode, warnings in lenient mode.

    Returns:
        The well-formed sequences, and the problems (paths like `animations/index.json[2].end`).
    """
    try:
        obj = strictjson.loads(raw, limits=limits)
    except ArfError as e:
        return [], [Problem(STREAM_INDEX, e.message, "error", e.code)]
    placed, problems = _shape_problems(obj, mode)
    seqs = [q for _, q in placed]
    problems += _sequence_problems(seqs, ranges, lambda k: f"{STREAM_INDEX}[{placed[k][0]}]")
    return seqs, problems


def parse_index(raw: bytes, *, limits: Limits = DEFAULT_LIMITS) -> list[NamedSequence]:
    """The sequences of an index.json, refusing a malformed one (unknown members are kept).

    Raises:
        MalformedError: not strict JSON, or not an array of well-formed `{name, uri, start, end}`.
    """
    seqs, problems = check_index(raw, None, mode="lenient", limits=limits)
    errors = [p for p in problems if p.severity == "error"]
    if errors:
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise MalformedError(f"{errors[0]}{more}")
    return seqs


def read_index(pkg: Package, *, limits: Limits = DEFAULT_LIMITS) -> list[NamedSequence]:
    """The package's named sequences; empty when it has no index.json."""
    if STREAM_INDEX not in pkg.reader:
        return []
    return parse_index(pkg.read_entry(STREAM_INDEX), limits=limits)


def _index_bytes(seqs: Iterable[NamedSequence]) -> bytes:
    return strictjson.dumps_canonical_form([s.to_json() for s in seqs])


def parse_sequence_spec(spec: str) -> tuple[str, int, int]:
    """`NAME:START:END` (the name may itself hold colons) as a (name, start, end) triple.

    Raises:
        UsageError: not three parts, or START/END are not non-negative integers.
    """
    parts = spec.rsplit(":", 2)
    if len(parts) != 3 or not parts[0] or not all(p.isascii() and p.isdigit() for p in parts[1:]):
        raise UsageError(f"sequence {spec!r} must be NAME:START:END with START and END in ticks")
    return parts[0], int(parts[1]), int(parts[2])
