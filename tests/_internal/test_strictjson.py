import json

import pytest

from arfsec._internal.strictjson import dumps_canonical_form, loads
from arfsec.errors import JsonError, LimitExceeded
from arfsec.limits import Limits


@pytest.mark.parametrize(
    ("text", "fragment", "position"),
    [
        ('{"a": 1, "a": 2}', "duplicate key 'a'", 9),
        ('{"x": {"b": 1, "c": [1, {"b": 2, "b": 3}]}}', "duplicate key 'b'", 33),
        ("[1, NaN]", "NaN is not a JSON value", 4),
        ('{"v": Infinity}', "Infinity is not a JSON value", 6),
        ('{"v": -Infinity}', "-Infinity is not a JSON value", 6),
        ("[9007199254740992]", "beyond the I-JSON range", 1),
        ("[-9007199254740993]", "beyond the I-JSON range", 1),
        ("[" + "1" * 400 + "]", "beyond the I-JSON range", 1),
        ("[1e400]", "beyond the binary64 range", 1),
        ('{"a": 1} 2', "extra data", 9),
        ('{"a": 1} x', "unexpected character", 9),
        ('{"a": "\x01"}', "control character", 6),
        ('{"a" 1}', "Expecting ':'", 5),
        ('{"a\\q": 1}', "invalid string", 1),
        ('["a\\q"]', "Invalid \\escape", 3),
    ],
)
def test_refused_with_position(text, fragment, position):
    with pytest.raises(JsonError) as e:
        loads(text)
    assert fragment in str(e.value)
    assert e.value.position == position


def test_position_has_line_and_column():
    with pytest.raises(JsonError) as e:
        loads('{\n  "a": 1,\n  "a": 2\n}')
    assert (e.value.line, e.value.column) == (3, 3)


def test_accepts_i_json_edges():
    assert loads("[9007199254740991, -9007199254740991, 1.5e308, 0.1]") == [
        9007199254740991, -9007199254740991, 1.5e308, 0.1]
    # Keys that repeat in *different* objects are fine.
    assert loads('[{"a": 1}, {"a": 2}]') == [{"a": 1}, {"a": 2}]


def test_deep_nesting_is_a_limit_not_recursion_error():
    with pytest.raises(LimitExceeded) as e:
        loads("[" * 100_000 + "]" * 100_000)
    assert e.value.limit == "max_json_depth"


def test_huge_document_refused_before_parsing():
    big = '"' + "x" * (50 * 1024 * 1024) + '"'
    with pytest.raises(LimitExceeded) as e:
        loads(big)
    assert e.value.limit == "max_json_size"


def test_invalid_utf8_and_bom():
    with pytest.raises(JsonError, match="invalid UTF-8"):
        loads(b'{"a": "\xff"}')
    with pytest.raises(JsonError, match="byte order mark"):
        loads(b'\xef\xbb\xbf{}')


def test_custom_limits():
    with pytest.raises(LimitExceeded):
        loads("[[[1]]]", limits=Limits(max_json_depth=2))


def test_canonical_form_is_stable():
    v = {"b": [1, 2.5, "é"], "a": {"x": None}}
    assert dumps_canonical_form(v) == dumps_canonical_form(loads(dumps_canonical_form(v)))
    assert dumps_canonical_form(v).endswith(b"\n")


# --- the fast path and the reference path give one verdict ---------------------------------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from arfsec._internal import strictjson  # noqa: E402
from tests._hypothesis import examples  # noqa: E402

_scalars = (st.none() | st.booleans() | st.integers(-(2**60), 2**60) | st.floats(allow_nan=True, allow_infinity=True)
            | st.text(alphabet=st.characters(codec="utf-8"), max_size=6))
_values = st.recursive(_scalars, lambda c: st.lists(c, max_size=4)
                       | st.lists(st.tuples(st.sampled_from(["a", "b", "c", "[", "\\\"", "é"]), c), max_size=4),
                       max_leaves=25)


def _dump(value: object, sep: str) -> str:
    """JSON text of `value`; a list of (key, value) pairs is an object (duplicate keys kept)."""
    if isinstance(value, list) and value and all(isinstance(p, tuple) for p in value):
        return "{" + sep.join(f"{json.dumps(k)}:{_dump(v, sep)}" for k, v in value) + "}"
    if isinstance(value, list):
        return "[" + sep.join(_dump(v, sep) for v in value) + "]"
    return json.dumps(value, allow_nan=True)


def _verdict(parse, text: str, depth: int) -> tuple[str, str]:  # type: ignore[no-untyped-def]
    try:
        return ("accepted", repr(parse(text, depth)))  # repr: 1 and 1.0 differ, as they must
    except (strictjson._Refused, ValueError, RecursionError, JsonError, LimitExceeded):
        return ("refused", "")


_SIGNIFICANT = '[]{}",:\\ 0123456789eE.-+ntfalsruNI\x01\n'


@settings(max_examples=examples(300), deadline=None)
@given(value=_values, sep=st.sampled_from([",", ", ", ",\n  "]), wrap=st.integers(0, 66),
       edits=st.lists(st.tuples(st.integers(0, 10_000), st.sampled_from(["insert", "delete", "replace"]),
                                st.sampled_from(_SIGNIFICANT)), max_size=3))
def test_fast_and_reference_paths_agree(value: object, sep: str, wrap: int, edits: list[tuple[int, str, str]]) -> None:
    text = "[" * wrap + _dump(value, sep) + "]" * wrap
    for at, op, ch in edits:
        at %= len(text) + 1
        text = (text[:at] + ch + text[at:] if op == "insert" else
                text[:at] + text[at + 1:] if op == "delete" else text[:at] + ch + text[at + 1:])
    fast = _verdict(strictjson._loads_fast, text, 64)
    reference = _verdict(strictjson._loads_reference, text, 64)
    assert fast == reference, text
    # and the public function reports the reference's error, position included
    try:
        strictjson._loads_reference(text, 64)
    except (JsonError, LimitExceeded) as expected:
        with pytest.raises(type(expected)) as got:
            loads(text)
        assert str(got.value) == str(expected)
