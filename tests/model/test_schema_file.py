"""The shipped JSON Schema (`arfsec/document.schema.json`, what `arf schema` prints without
importing pydantic) is exactly what the document model generates."""

from __future__ import annotations

from arfsec import document_schema
from arfsec.docschema import SCHEMA_FILE, _render
from arfsec.model import document_json_schema


def test_the_shipped_schema_is_the_models() -> None:
    generated = document_json_schema()
    assert document_schema() == generated, "the model changed: run `python -m arfsec.docschema`"
    assert SCHEMA_FILE.read_text(encoding="utf-8") == _render(generated)
