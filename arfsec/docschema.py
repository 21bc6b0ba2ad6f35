"""The JSON Schema of the canonical ARF document, as shipped with arfsec.

`arf schema` prints it from `document.schema.json` beside this module instead of generating it
from the pydantic models, so the command imports neither pydantic nor the model (issue 15's
start-up budget). `arfsec.model.document_json_schema()` is the source of truth:
tests/model/test_schema_file.py checks that the shipped file is exactly what it generates, and
`python -m arfsec.docschema` rewrites the file after a change to the model.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

__all__ = ["SCHEMA_FILE", "document_schema"]

SCHEMA_FILE = Path(__file__).with_name("document.schema.json")


def document_schema() -> dict[str, Any]:
    """The shipped JSON Schema (draft 2020-12) of the canonical ARF document."""
    schema: dict[str, Any] = json.loads(SCHEMA_FILE.read_text(encoding="utf-8"))
    return schema


def _render(schema: dict[str, Any]) -> str:
    return json.dumps(schema, indent=2, ensure_ascii=False, sort_keys=False) + "\n"


def main() -> None:
    from arfsec.model import document_json_schema

    SCHEMA_FILE.write_text(_render(document_json_schema()), encoding="utf-8")
    sys.stdout.write(f"wrote {SCHEMA_FILE}\n")


if __name__ == "__main__":
    main()
