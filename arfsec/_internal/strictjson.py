"""Strict I-JSON parsing (RFC 7493) with the position of every problem.

Signatures and policies depend on every reader seeing the same values, so a document with
duplicate keys (which copy wins?), NaN/Infinity (not JSON), integers beyond 2**53 (silently
rounded by most readers) or floats beyond binary64 range is refused, never repaired.

Two paths, one answer. The fast path is the C parser with hooks that refuse duplicate keys,
out-of-range numbers and bare constants, after a count of bracket depth outside strings
(the C parser alone would raise `RecursionError` on deeply nested input). It decides only
acceptance: on any refusal the reference path, one tokenising pass in Python that checks
structure and knows where it is, runs and raises the first problem with its position. The
reference is five times slower, so only bad input pays for it; a differential property test
holds the two to the same verdict and the same values.

Only bad input pays, but it must not pay for the whole document: a 32 MiB `arf.json` with a
duplicate key at its end would cost the tokenising pass 40 s. So the reference path steps over
every container (and, in arrays, every run of plain scalars) that the C parser with the same
refusing hooks accepts, and tokenises only the containers on the way to the problem: its cost
is the C parse times the nesting depth plus the Python pass over the members of the
containers that hold the problem, not over the document.

Lone surrogates (`"\ud800"` not followed by a low surrogate, or a low one alone) are refused,
as I-JSON requires (RFC 7493 section 2.1): they are not Unicode characters, and later code that
encodes the string to UTF-8 would fail with an untyped error.
"""

from __future__ import annotations

import itertools
import json
import math
import re
from typing import Any

from arfsec.errors import JsonError, LimitExceeded
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = ["dumps_canonical_form", "loads"]

I_JSON_MAX_INT = 2**53 - 1

_TOKEN = re.compile(
    r"""
    (?P<ws>[ \t\r\n]+)
  | (?P<str>"[^"\\\x00-\x1f]*(?:\\.[^"\\\x00-\x1f]*)*")
  | (?P<num>-?(?:0|[1-9][0-9]*)(?P<frac>\.[0-9]+)?(?P<exp>[eE][+-]?[0-9]+)?)
  | (?P<punct>[\[\]{}:,])
  | (?P<lit>true|false|null)
    """,
    re.VERBOSE,
)
_BAD_CONSTANT = re.compile(r"-?(?:NaN|Infinity|inf|nan)")
# For the depth count: strings (their brackets do not count) and innermost bracket pairs.
_ANY_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"', re.S)
_INNERMOST = re.compile(r"\[[^\[\]{}]*\]|\{[^\[\]{}]*\}")
_BRACKET = re.compile(r"[\[\]{}]")
# A surrogate escape (a literal prefix, so the search runs at substring speed).
_SURROGATE_ESCAPE = re.compile(r"\\u[dD][89a-fA-F]")
_BRACKET_OR_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"|[\[\]{}]', re.S)
_SURROGATE = re.compile(r"[\ud800-\udfff]")
# In an array, a run of scalars that cannot be refused: strings without surrogate escapes,
# integers of at most 15 digits (below 2**53), decimals with a two-digit exponent (finite).
_SAFE_RUN = re.compile(
    r"""(?:[ \t\r\n]*
        (?:"(?:[^"\\\x00-\x1f]|\\["\\/bfnrt]|\\u(?![dD][89a-fA-F])[0-9a-fA-F]{4})*"
          |-?(?:0|[1-9][0-9]{0,14})(?:\.[0-9]{1,15})?(?:[eE][+-]?[0-9]{1,2})?
          |true|false|null)
        [ \t\r\n]*,)++""",
    re.VERBOSE,
)


class _Refused(Exception):
    """The fast path will not accept the text; the reference path says why and where."""


class _Unfolded(_Refused):
    """The depth count did not fold the brackets away: too deep, or unbalanced."""


def _locate(text: str, pos: int) -> tuple[int, int]:
    line = text.count("\n", 0, pos) + 1
    col = pos - (text.rfind("\n", 0, pos) + 1) + 1
    return line, col


def _fail(text: str, message: str, pos: int) -> JsonError:
    line, col = _locate(text, pos)
    return JsonError(message, pos, line, col)


def _check_number(text: str, m: re.Match[str]) -> None:
    token = m.group("num")
    if m.group("frac") is None and m.group("exp") is None:
        # Integer: compare by digit count first so a 10,000-digit literal costs nothing.
        digits = len(token.lstrip("-"))
        if digits > 16 or abs(int(token)) > I_JSON_MAX_INT:
            raise _fail(text, f"integer {token[:24]} is beyond the I-JSON range ±(2**53-1)",
                        m.start())
    elif not math.isfinite(float(token)):
        raise _fail(text, f"number {token[:24]} is beyond the binary64 range", m.start())


def _has_lone_surrogate(value: Any) -> bool:
    """Whether any key or string in a parsed value holds a surrogate (json pairs valid ones)."""
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, str):
            if _SURROGATE.search(v):
                return True
        elif isinstance(v, dict):
            stack.extend(v.keys())
            stack.extend(v.values())
        elif isinstance(v, list):
            stack.extend(v)
    return False


def _may_hold_surrogate(text: str, start: int = 0, end: int | None = None) -> bool:
    """A surrogate escape, or a raw surrogate (a `str` input can hold one), in text[start:end].

    Substring search and encoding run in C; a character-class regex over 32 MiB would not.
    """
    stop = len(text) if end is None else end
    if text.find("\\u", start, stop) >= 0 and _SURROGATE_ESCAPE.search(text, start, stop):
        return True
    part = text if start == 0 and stop == len(text) else text[start:stop]
    if part.isascii():
        return False
    try:
        part.encode("utf-8")
    except UnicodeEncodeError:
        return True
    return False


def _check_string(text: str, m: re.Match[str]) -> None:
    if not _may_hold_surrogate(m.group()):
        return
    try:
        value = json.loads(m.group())
    except ValueError:
        return  # an invalid escape: the final parse reports it with its position
    hit = _SURROGATE.search(value)
    if hit:
        raise _fail(text, f"lone surrogate U+{ord(hit.group()):04X} in string (I-JSON, RFC 7493 "
                          "section 2.1)", m.start())


def _skip_value(text: str, pos: int, limit_at: int | None) -> int | None:
    """End of the container at `pos` if the C parser with the refusing hooks accepts it and it
    ends before the first bracket that breaks the depth limit (`limit_at`)."""
    try:
        value, end = _STRICT.scan_once(text, pos)  # type: ignore[attr-defined]
    except (_Refused, ValueError, RecursionError, StopIteration):
        return None
    if limit_at is not None and end > limit_at:
        return None
    if _may_hold_surrogate(text, pos, end) and _has_lone_surrogate(value):
        return None
    return int(end)


_NON_BRACKET_BYTES = bytes(b for b in range(256) if b not in b"[]{}")
_STEP = {ord("["): 1, ord("{"): 1, ord("]"): -1, ord("}"): -1}
_CHUNK = 1 << 16


def _depth_overflow(text: str, max_depth: int) -> int | None:
    """Offset of the first bracket nested deeper than `max_depth`, counting outside strings.

    Until the reference scan meets its first problem it agrees with this count, so a container
    that ends before this offset cannot break the depth limit. Strings are blanked to spaces of
    the same length (offsets hold; the string matches are those of `_BRACKET_OR_STRING`, as a
    bracket holds no quote); the brackets' running depth is then computed in C (bytes.translate,
    accumulate, list.index), and the offending bracket found again by its ordinal, chunk by chunk:
    no Python work per token of a large document (an attack's document is large by design).
    """
    blanked = _ANY_STRING.sub(lambda m: " " * (m.end() - m.start()), text)
    brackets = blanked.encode("utf-8", "surrogatepass").translate(None, _NON_BRACKET_BYTES)
    try:
        k = list(itertools.accumulate(map(_STEP.__getitem__, brackets))).index(max_depth + 1)
    except ValueError:
        return None
    start = 0
    while True:  # skip whole chunks by counting their brackets, then find the k-th in its chunk
        chunk = blanked[start:start + _CHUNK]
        count = chunk.count("[") + chunk.count("]") + chunk.count("{") + chunk.count("}")
        if k < count:
            return start + next(itertools.islice(_BRACKET.finditer(chunk), k, None)).start()
        k -= count
        start += _CHUNK


def _scan(text: str, max_depth: int, skip: bool = False, limit_at: int | None = None) -> None:
    """Validate structure token by token; raise JsonError at the first problem.

    With `skip`, containers the C parser accepts are stepped over whole (when they end before
    `limit_at`, see `_depth_overflow`), and so are runs of plain scalars in arrays.
    """
    stack: list[tuple[str, set[str]]] = []  # ("{" with keys seen) or ("[", unused)
    expect_key = False
    pos = 0
    n = len(text)
    match = _TOKEN.match
    seen_value = False
    while pos < n:
        m = match(text, pos)
        if m is None:
            bad = _BAD_CONSTANT.match(text, pos)
            if bad:
                raise _fail(text, f"{bad.group()} is not a JSON value", pos)
            ch = text[pos]
            if ch == '"':
                raise _fail(text, "unterminated string or control character in string", pos)
            raise _fail(text, f"unexpected character {ch!r}", pos)
        kind = m.lastgroup
        if kind == "ws":
            pos = m.end()
            continue
        if not stack and seen_value:
            raise _fail(text, "extra data after the JSON value", pos)
        if kind == "punct":
            ch = m.group()
            if skip and stack and ch in "[{":  # the whole document has already failed
                end = _skip_value(text, pos, limit_at)
                if end is not None:
                    if not stack:
                        seen_value = True
                    pos = end
                    continue
            if ch in "[{":
                if len(stack) >= max_depth:
                    line, col = _locate(text, pos)
                    raise LimitExceeded("max_json_depth", len(stack) + 1, max_depth,
                                        f"line {line} column {col}")
                stack.append((ch, set()))
                expect_key = ch == "{"
            elif ch in "]}":
                if not stack or stack[-1][0] != ("[" if ch == "]" else "{"):
                    raise _fail(text, f"unbalanced {ch!r}", pos)
                stack.pop()
                expect_key = False
                if not stack:
                    seen_value = True
            elif ch == ",":
                expect_key = bool(stack) and stack[-1][0] == "{"
            pos = m.end()
            if skip and ch in "[," and stack and stack[-1][0] == "[":
                run = _SAFE_RUN.match(text, pos)
                if run is not None:
                    pos = run.end()
            continue
        if kind == "str" and expect_key:
            try:
                key = json.loads(m.group())
            except ValueError as e:  # an invalid escape such as \q
                raise _fail(text, f"invalid string: {getattr(e, 'msg', e)}", m.start()) from None
            _check_string(text, m)
            keys = stack[-1][1]
            if key in keys:
                raise _fail(text, f"duplicate key {key!r}", m.start())
            keys.add(key)
            expect_key = False
        elif kind == "num":
            _check_number(text, m)
        elif kind == "str":
            _check_string(text, m)
        if not stack:
            seen_value = True
        pos = m.end()


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON value")


def loads(data: str | bytes | bytearray | memoryview, *, limits: Limits = DEFAULT_LIMITS) -> Any:
    """Parse strict I-JSON; raise `JsonError` (with position) or `LimitExceeded`."""
    size = len(data)
    if size > limits.max_json_size:
        raise LimitExceeded("max_json_size", size, limits.max_json_size)
    if isinstance(data, str):
        text = data
    else:
        raw = bytes(data)
        if raw.startswith(b"\xef\xbb\xbf"):
            raise JsonError("byte order mark before JSON text", 0, 1, 1)
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as e:
            raise JsonError(f"invalid UTF-8 ({e.reason})", e.start, *_locate_bytes(raw, e.start)) from None
    limit_at = None
    try:
        return _loads_fast(text, limits.max_json_depth)
    except _Unfolded:
        limit_at = _depth_overflow(text, limits.max_json_depth)
    except (_Refused, ValueError, RecursionError):
        pass
    # Raises the first problem with its position (and, were the paths ever to disagree, the
    # reference decides: it defines what is accepted).
    return _loads_reference(text, limits.max_json_depth, skip=True, limit_at=limit_at)


def _loads_reference(text: str, max_depth: int, *, skip: bool = False, limit_at: int | None = None) -> Any:
    _scan(text, max_depth, skip, limit_at)
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except (ValueError, RecursionError) as e:  # the scan should have caught it: be safe anyway
        pos = getattr(e, "pos", 0) or 0
        raise _fail(text, str(getattr(e, "msg", e)), pos) from None


def _loads_fast(text: str, max_depth: int) -> Any:
    # Depth without a Python loop over the text: each pass of the C regex engine folds the
    # innermost containers, so a document of depth D takes D passes and one that finds none.
    skeleton = _ANY_STRING.sub('""', text)
    for _ in range(max_depth + 1):
        skeleton, folded = _INNERMOST.subn("0", skeleton)
        if not folded:
            break
    else:
        raise _Unfolded
    if _BRACKET.search(skeleton):
        raise _Unfolded
    value = json.loads(text, object_pairs_hook=_unique_object, parse_int=_i_json_int, parse_float=_finite_float,
                       parse_constant=_refuse_constant)
    if _may_hold_surrogate(text) and _has_lone_surrogate(value):
        raise _Refused
    return value


def _unique_object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    obj = dict(pairs)
    if len(obj) != len(pairs):
        raise _Refused
    return obj


def _i_json_int(token: str) -> int:
    if len(token) < 16:  # at most 15 digits: below 2**53 whatever they are
        return int(token)
    if len(token.lstrip("-")) > 16:
        raise _Refused
    value = int(token)
    if abs(value) > I_JSON_MAX_INT:
        raise _Refused
    return value


def _finite_float(token: str) -> float:
    value = float(token)
    if not math.isfinite(value):
        raise _Refused
    return value


def _refuse_constant(name: str) -> Any:
    raise _Refused


# The C parser with the fast path's refusing hooks, for stepping over accepted containers.
_STRICT = json.JSONDecoder(object_pairs_hook=_unique_object, parse_int=_i_json_int, parse_float=_finite_float,
                           parse_constant=_refuse_constant)


def _locate_bytes(raw: bytes, pos: int) -> tuple[int, int]:
    line = raw.count(b"\n", 0, pos) + 1
    return line, pos - (raw.rfind(b"\n", 0, pos) + 1) + 1


def dumps_canonical_form(value: Any) -> bytes:
    """Stable, human-readable JSON for files we write (not the RFC 8785 signing form).

    Two-space indent and insertion order keep diffs of `arf.json` readable; the same model
    always serialises to the same bytes, which makes `pack` deterministic.
    """
    return (json.dumps(value, indent=2, ensure_ascii=False, allow_nan=False) + "\n").encode()
