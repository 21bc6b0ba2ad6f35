import json

import pytest

from arfsec.errors import DocumentInvalid, JsonError
from arfsec.model import Document, document_json_schema, parse_document, serialize_document
from tests.model.factory import document, entry_names


def test_minimal_document_is_valid_in_both_modes():
    for mode in ("strict", "lenient"):
        parsed = parse_document(json.dumps(document()), mode=mode, entry_names=entry_names(document()))
        assert parsed.warnings == []
        assert parsed.document.metadata.name == "Alice"


def test_unknown_members_and_collections_round_trip():
    d = document()
    d["x-vendor"] = {"nested": [1, 2, {"k": None}]}
    d["components"]["gaussianSplats"] = [{"id": 0, "means": 9}]
    d["components"]["nodes"][0]["x-note"] = "kept"
    d["metadata"]["ethnicity"] = "unspecified"
    d["data"][0]["x-hash"] = "abc"
    parsed = parse_document(json.dumps(d))
    again = json.loads(serialize_document(parsed.document))
    assert again == d
    assert parsed.document.components.unknown_members() == {"gaussianSplats": [{"id": 0, "means": 9}]}


def test_serialisation_is_deterministic_and_reparses():
    doc = parse_document(json.dumps(document())).document
    a = serialize_document(doc)
    assert a == serialize_document(parse_document(a).document)


def test_shape_errors_name_the_json_path():
    d = document()
    d["components"]["nodes"][1]["rotation"] = [0, 0, 1]
    d["components"]["skins"][0]["weights"] = "2"
    del d["metadata"]["gender"]
    with pytest.raises(DocumentInvalid) as e:
        parse_document(d)
    paths = {p.path for p in e.value.problems}
    assert "$.components.nodes[1].rotation" in paths
    assert "$.components.skins[0].weights" in paths
    assert "$.metadata.gender" in paths


def test_types_are_strict_no_coercion():
    d = document()
    d["structure"]["assets"][0]["id"] = "0"
    with pytest.raises(DocumentInvalid, match=r"assets\[0\]\.id"):
        parse_document(d)
    d = document()
    d["components"]["nodes"][0]["translation"] = [0, True, 0]
    with pytest.raises(DocumentInvalid):
        parse_document(d)


def test_json_problems_come_with_position():
    text = json.dumps(document()).replace('"name": "Alice"', '"name": "Alice", "name": "Bob"')
    with pytest.raises(JsonError, match="duplicate key 'name'"):
        parse_document(text)
    with pytest.raises(JsonError, match="NaN"):
        parse_document(json.dumps(document()).replace('"age": 31', '"age": NaN'))


def test_top_level_must_be_object():
    with pytest.raises(DocumentInvalid, match="must be a JSON object"):
        parse_document("[]")


def test_schema_covers_the_five_sections():
    schema = document_json_schema()
    assert set(schema["required"]) == {"preamble", "metadata", "structure", "components", "data"}
    assert "Node" in schema["$defs"]
    jsonschema = pytest.importorskip("jsonschema", reason="jsonschema not installed")
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.validate(document(), schema)


def test_model_construction_by_name():
    doc = Document.model_validate(document())
    assert doc.components.nodes is not None and doc.components.nodes[2].transform is not None
