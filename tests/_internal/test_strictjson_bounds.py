"""Issue 10 attacks on strict JSON: lone surrogates, and a late problem in a large document."""

from __future__ import annotations

import io
import json
import random
import zipfile

import pytest

from arfsec._internal import strictjson
from arfsec._internal.strictjson import loads
from arfsec.errors import DocumentInvalid, JsonError, LimitExceeded, MalformedError
from arfsec.limits import MiB
from arfsec.model import parse_document
from arfsec.package import Package
from tests.bounds import refused_cheaply
from tests.model.factory import document


@pytest.mark.parametrize(
    ("text", "position"),
    [
        ('["\\ud800"]', 1),                      # high surrogate alone
        ('["\\udc00"]', 1),                      # low surrogate alone
        ('{"a": "x\\uDBFFy"}', 6),               # high followed by a non-surrogate
        ('{"\\ud83d": 1}', 1),                   # in a key
        ('[["ok"], {"k": "\\ude00\\ud83d"}]', 15),  # a pair in the wrong order
        ('["\ud800"]', 1),                       # a raw surrogate in a str input
    ],
)
def test_lone_surrogates_are_refused_with_their_position(text: str, position: int) -> None:
    with pytest.raises(JsonError, match="lone surrogate") as e:
        loads(text)
    assert e.value.position == position


def test_paired_surrogates_and_look_alikes_are_accepted() -> None:
    assert loads('["\\ud83d\\ude00"]') == ["\U0001f600"]
    assert loads('["\\\\ud800"]') == ["\\ud800"]  # an escaped backslash, then plain text
    assert loads(b'["\xf0\x9f\x98\x80"]') == ["\U0001f600"]


@pytest.mark.parametrize("mode", ["strict", "lenient"])
def test_document_with_a_lone_surrogate_is_refused_in_both_modes(mode: str) -> None:
    d = document()
    raw = json.dumps(d).replace('"Alice"', '"Al\\ud800ice"').encode()
    with pytest.raises(MalformedError, match="lone surrogate"):
        parse_document(raw, mode=mode)  # type: ignore[arg-type]


def _late_duplicate(size: int, noise: int = 0) -> str:
    """A document of at most `size` characters whose only problem is a duplicate key at its end;
    `noise` random hex digits per item set how well it compresses."""
    rnd = random.Random(7)
    items, total = [], 64
    while True:
        tail = f"{rnd.getrandbits(4 * noise):0{noise}x}" if noise else ""
        item = json.dumps({"id": 1, "name": "x" * 1500 + tail, "type": "application/mpeg.arf.dense",
                           "uri": "a/b.bin"})
        if total + len(item) + 1 > size:
            break
        items.append(item)
        total += len(item) + 1
    return '{"data": [' + ",".join(items) + '], "metadata": {"id": 1, "id": 2}}'


@pytest.mark.slow
def test_late_duplicate_key_in_32_mib_is_located_in_bounded_cost() -> None:
    text = _late_duplicate(32 * MiB - 8192)
    assert len(text) <= 32 * MiB
    err = refused_cheaply(JsonError, lambda: loads(text))
    assert "duplicate key 'id'" in str(err)
    assert err.position == text.rindex('"id": 2')


@pytest.mark.slow
def test_late_duplicate_key_in_a_260_kib_package_is_refused_in_bounded_cost() -> None:
    # The bomb: a 32 MiB arf.json compresses to a small package; every open paid 40 s.
    d = document()
    d["padding"] = "PADDING"
    doc = json.dumps(d).replace('"PADDING"', _late_duplicate(32 * MiB - 16384, noise=12)).encode()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("arf.json", doc)
    data = buf.getvalue()
    assert len(data) < 300 * 1024 and len(doc) <= 32 * MiB  # a ratio under max_compression_ratio
    err = refused_cheaply(MalformedError, lambda: Package.open(data))
    assert "duplicate key 'id'" in str(err)


def _prefixed(objects: int, scalars: int, late: str) -> tuple[str, int]:
    prefix = ('{"a": [' + ",".join(['{"x": [1, 2.5, "s", true, null]}'] * objects) + '], "b": ['
              + "7," * scalars + '8], "c": ')
    return prefix + late + "}", len(prefix)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("late", "fragment"),
    [
        ('{"k": 1, "k": 2}', "duplicate key 'k'"),
        ("[1e999]", "binary64"),
        ("[12345678901234567890]", "I-JSON range"),
        ('["\\ud800"]', "lone surrogate"),
        ("[1, 2", "unbalanced '}'"),
        ('{"k" 1}', "Expecting ':'"),
    ],
)
def test_located_scan_steps_over_what_the_c_parser_accepts(late: str, fragment: str) -> None:
    # Small: the bounded path reports exactly what the token-by-token reference reports.
    small, small_prefix = _prefixed(50, 200, late)
    with pytest.raises(JsonError) as reference:
        strictjson._loads_reference(small, 64)
    with pytest.raises(JsonError) as bounded:
        loads(small)
    assert fragment in str(reference.value) and str(bounded.value) == str(reference.value)
    # Large: 30,000 objects and 120,000 scalars before the problem, each several Python steps
    # for the token scanner; stepped over, they cost a C parse.
    big, big_prefix = _prefixed(30_000, 120_000, late)
    err = refused_cheaply(JsonError, lambda: loads(big))
    assert fragment in str(err)
    assert err.position - big_prefix == reference.value.position - small_prefix


@pytest.mark.slow
def test_depth_beyond_the_limit_late_in_a_large_document_is_located() -> None:
    text = '{"a": [' + ",".join(['{"x": [1]}'] * 200_000) + '], "b": ' + "[" * 70 + "]" * 70 + "}"
    err = refused_cheaply(LimitExceeded, lambda: loads(text))
    assert err.limit == "max_json_depth"
    assert err.context["where"].startswith("line 1 column")
    assert int(err.context["where"].rsplit(" ", 1)[1]) == text.index("[" * 64) + 64


def test_document_invalid_is_not_hidden_by_the_bounded_path() -> None:
    with pytest.raises(DocumentInvalid):
        parse_document(json.dumps({"preamble": {}}).encode())
