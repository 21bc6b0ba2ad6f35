"""The ARF document model: parse, check, serialise. No I/O, no crypto.

```python
from arfsec.model import parse_document
parsed = parse_document(open("arf.json", "rb").read())   # lenient: reads known producers
for w in parsed.warnings:
    print(w)                                              # $.skins[0].weights: two tensors ...
doc = parsed.document
```
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pydantic import ValidationError

from arfsec._internal import strictjson
from arfsec.errors import DocumentInvalid, Problem
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.model.checks import Mode, Report, check_document, check_entries
from arfsec.model.derive import derive_missing
from arfsec.model.document import *  # noqa: F403
from arfsec.model.document import DOCUMENT_ENTRY, Document
from arfsec.model.document import __all__ as _document_all
from arfsec.model.index import DocumentIndex, LodSelection

__all__ = [
    *_document_all,
    "DocumentIndex",
    "LodSelection",
    "Mode",
    "ParsedDocument",
    "Report",
    "check_document",
    "check_entries",
    "document_json_schema",
    "parse_document",
    "serialize_document",
]


@dataclass
class ParsedDocument:
    document: Document
    warnings: list[Problem] = field(default_factory=list)
    #: The bytes that were parsed, kept so signatures cover what was received.
    raw: bytes | None = None


def _json_path(loc: tuple[int | str, ...]) -> str:
    out = "$"
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else f".{part}"
    return out


def _data_path(obj: Any, loc: tuple[int | str, ...], missing: bool) -> str:
    """Map a pydantic location onto the JSON: union branch tags are not in the data."""
    kept: list[int | str] = []
    cur = obj
    for i, part in enumerate(loc):
        in_dict = isinstance(cur, dict) and isinstance(part, str) and part in cur
        in_list = isinstance(cur, list) and isinstance(part, int) and 0 <= part < len(cur)
        if in_dict or in_list:
            cur = cur[part]
        elif missing and i == len(loc) - 1 and isinstance(cur, dict):
            pass
        else:
            continue
        kept.append(part)
    return _json_path(tuple(kept))


def _shape_problems(e: ValidationError, obj: Any) -> list[Problem]:
    seen: set[tuple[str, str]] = set()
    problems: list[Problem] = []
    for err in e.errors(include_url=False):
        path = _data_path(obj, tuple(err["loc"]), err["type"] == "missing")
        msg = err["msg"]
        if err["type"] == "missing":
            msg = f"required member {err['loc'][-1]!r} is missing"
        if (path, msg) not in seen:  # unions report once per branch
            seen.add((path, msg))
            problems.append(Problem(path, msg, "error", err["type"]))
    return problems


def parse_document(
    source: bytes | str | dict[str, Any],
    *,
    mode: Mode = "lenient",
    entry_names: set[str] | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> ParsedDocument:
    """Parse and check an ARF document.

    Args:
        source: the `arf.json` bytes or text (parsed as strict I-JSON), or an already parsed object.
        mode: `"strict"` refuses every deviation from what arfsec writes; `"lenient"` accepts
            the known producers' variants and reports each as a warning.
        entry_names: the container's entry names, to check that every data uri exists.

    Raises:
        JsonError, LimitExceeded: the bytes are not strict JSON or are too large or deep.
        DocumentInvalid: one or more rules are broken; `.problems` lists them all.
    """
    raw: bytes | None = None
    if isinstance(source, dict):
        obj: Any = source
    else:
        raw = source.encode() if isinstance(source, str) else bytes(source)
        obj = strictjson.loads(raw, limits=limits)
    if not isinstance(obj, dict):
        raise DocumentInvalid([Problem("$", f"the document must be a JSON object, not {type(obj).__name__}")])
    for key, value in obj.items():
        if isinstance(value, list) and len(value) > limits.max_collection_items:
            raise DocumentInvalid([Problem(f"$.{key}", f"{len(value)} items exceed the limit of "
                                           f"{limits.max_collection_items}", "limit_exceeded")])
    # Members some producers omit are derived first, so the checks see one shape and each
    # derivation is reported as the producer variant it is (an error when strict).
    obj, derived = derive_missing(obj)
    try:
        doc = Document.model_validate(obj)
    except ValidationError as e:
        problems = _shape_problems(e, obj)
        raise DocumentInvalid([Problem(d.path, d.message, "error", "derived") for d in derived] + problems) from None
    report = check_document(doc, mode)
    if any(d.path == "$.metadata.age" for d in derived):  # the derivation already says -1 is unknown
        report.warnings = [w for w in report.warnings if w.code != "age_unknown"]
    for d in derived:
        report.deviation(d.path, d.message, "derived")
    if entry_names is not None:
        check_entries(doc, entry_names, report)
    if report.errors:
        raise DocumentInvalid(report.errors, report.warnings)
    return ParsedDocument(doc, report.warnings, raw)


def serialize_document(doc: Document) -> bytes:
    """The bytes arfsec writes for `arf.json`: stable for a given model."""
    return strictjson.dumps_canonical_form(doc.to_json_obj())


def document_json_schema() -> dict[str, Any]:
    """JSON Schema (draft 2020-12) of the document as pydantic validates it."""
    schema = Document.model_json_schema(mode="validation")
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["$id"] = "https://arfsec.dev/schema/arf-document-1.0.json"
    schema["title"] = "ARF document (arfsec canonical form)"
    return schema


_ = DOCUMENT_ENTRY, DocumentIndex, LodSelection, Report
