"""Members one producer writes and another omits are derived (lenient) or refused (strict)."""

from __future__ import annotations

import json
from typing import Any

import pytest

from arfsec.errors import DocumentInvalid
from arfsec.model import parse_document
from tests.model.factory import document, entry_names


def _renumber_nodes_without_ids(d: dict[str, Any]) -> None:
    """The Annex A schema's reading: nodes without `id`, referenced by position."""
    pos = {n["id"]: i for i, n in enumerate(d["components"]["nodes"])}
    for n in d["components"]["nodes"]:
        del n["id"]
        if "parent" in n:
            n["parent"] = pos[n["parent"]]
        if "children" in n:
            n["children"] = [pos[c] for c in n["children"]]
    sk = d["components"]["skeletons"][0]
    sk["root"], sk["joints"] = pos[sk["root"]], [pos[j] for j in sk["joints"]]


CASES = [
    ("asset id", lambda d: d["structure"]["assets"][0].pop("id"), "$.structure.assets[0].id", "derived 0"),
    ("age", lambda d: d["metadata"].pop("age"), "$.metadata.age", "derived -1"),
    ("gender", lambda d: d["metadata"].pop("gender"), "$.metadata.gender", "derived 'unspecified'"),
    ("profile list", lambda d: d["preamble"].update(supportedAnimations=["arf-body-v1", "arf-face-v1", "x"]),
     "$.preamble.supportedAnimations", "a list of profiles"),
    ("node ids", _renumber_nodes_without_ids, "$.components.nodes[2].id", "derived 2 from its position"),
]


@pytest.mark.parametrize(("name", "mutate", "path", "fragment"), CASES, ids=[c[0] for c in CASES])
def test_derived_member_warns_lenient_and_is_refused_strict(name: str, mutate: Any, path: str,
                                                            fragment: str) -> None:
    d = document()
    mutate(d)
    raw = json.dumps(d)
    parsed = parse_document(raw, mode="lenient", entry_names=entry_names(d))
    assert any(w.path == path and fragment in w.message and w.code == "derived" for w in parsed.warnings)
    with pytest.raises(DocumentInvalid) as e:
        parse_document(raw, mode="strict", entry_names=entry_names(d))
    assert any(p.path == path and fragment in p.message for p in e.value.problems)
    assert json.loads(raw) == d  # the caller's object is never changed


def test_derived_values_are_what_the_rest_implies() -> None:
    d = document()
    _renumber_nodes_without_ids(d)
    d["structure"]["assets"][0].pop("id")
    d["preamble"]["supportedAnimations"] = ["arf-body-v1", "arf-face-v1", "arf-landmark-v1", "vendor-x"]
    doc = parse_document(json.dumps(d), entry_names=entry_names(d)).document
    assert [n.id for n in doc.components.nodes or []] == [0, 1, 2]
    assert doc.structure.assets[0].id == 0
    sa = doc.preamble.supportedAnimations
    assert sa is not None and sa.bodyAnimations == ["arf-body-v1"] and sa.faceAnimations == ["arf-face-v1"]
    assert sa.landmarkAnimations == ["arf-landmark-v1"] and doc.preamble.proprietaryAnimations == ["vendor-x"]


def test_a_derived_id_never_takes_one_in_use() -> None:
    d = document()
    assets = d["structure"]["assets"]
    assets.append(json.loads(json.dumps(assets[0])))
    assets[1]["name"], assets[1]["isMain"] = "second", False
    assets[0]["id"] = 1  # position 1 is taken by the first asset's explicit id
    del assets[1]["id"]
    doc = parse_document(json.dumps(d), entry_names=entry_names(d)).document
    assert [a.id for a in doc.structure.assets] == [1, 2]
