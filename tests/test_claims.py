"""The speed claims of the docs and the benchmarks that measure them (benchmarks/claims.py;
issue 15 item 5): every registered quote is still in its doc, every benchmark exists, and each
claim's figure is the number the doc quotes. Nothing is run or timed here."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("claims", ROOT / "benchmarks" / "claims.py")
assert _spec is not None and _spec.loader is not None
claims = importlib.util.module_from_spec(_spec)
sys.modules["claims"] = claims  # dataclasses look their module up
_spec.loader.exec_module(claims)


@pytest.mark.parametrize("claim", claims.CLAIMS, ids=[c.name for c in claims.CLAIMS])
def test_each_claim_is_in_its_doc_and_has_its_benchmark(claim) -> None:  # type: ignore[no-untyped-def]
    text = (ROOT / claim.doc).read_text(encoding="utf-8")
    assert claim.quote in text, f"{claim.doc} no longer says {claim.quote!r}: update benchmarks/claims.py"
    assert (ROOT / "benchmarks" / claim.bench[0]).is_file()
    figures = [float(x) for x in re.findall(r"\d+\.\d+|\d+", claim.quote)]
    assert claim.claimed in figures, f"the quote {claim.quote!r} does not state {claim.claimed}"
    re.compile(claim.measured)
    re.compile(claim.baseline)


def test_the_names_are_unique_and_the_verdict_can_fail() -> None:
    names = [c.name for c in claims.CLAIMS]
    assert len(names) == len(set(names))
    c = claims.CLAIMS[0]
    assert c.holds(c.claimed) and not c.holds(c.claimed * (0.5 if not c.lower_is_better else 2))
