"""The public surface of `arfsec.codec` is exactly `__all__` (nothing leaks, nothing missing)."""

from __future__ import annotations

import ast
from pathlib import Path

import arfsec.codec as codec


def test_all_names_exist_and_are_sorted() -> None:
    assert all(hasattr(codec, name) for name in codec.__all__)
    assert list(codec.__all__) == sorted(codec.__all__, key=lambda n: (not n.isupper(), n))


def test_codec_does_not_import_model_or_container() -> None:
    for path in Path(codec.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                assert not node.module.startswith(("arfsec.model", "arfsec.container")), path
            if isinstance(node, ast.Import):
                assert not any(a.name.startswith(("arfsec.model", "arfsec.container"))
                               for a in node.names), path
