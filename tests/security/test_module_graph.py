"""The modules of `arfsec/security/` form no import cycle, and none grows back into a monolith.

Every `import` counts (module level, function bodies and TYPE_CHECKING blocks): a deferred
import that closes a cycle is still a cycle, just one that fails later and only sometimes
(the one between `contentkeys` and `package_protect` was of that kind; `itemkeys` is now the
seam). `from arfsec.security import x` counts as an edge to the module `x` when `x` is one,
and to the package's lazy facade otherwise, which no module of the package may use.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.conftest import ROOT

PACKAGE = ROOT / "arfsec" / "security"
PREFIX = "arfsec.security"
#: Lines a module may reach before it should be split by job (the protection code was 736).
MAX_LINES = 450


def _modules() -> dict[str, Path]:
    return {p.stem if p.stem != "__init__" else "": p for p in sorted(PACKAGE.glob("*.py"))}


def _imports(path: Path, modules: set[str]) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module == PREFIX:
                out.update(a.name if a.name in modules else "" for a in node.names)
            elif node.module.startswith(PREFIX + "."):
                out.add(node.module.split(".")[2])
        elif isinstance(node, ast.Import):
            out.update(a.name.split(".")[2] for a in node.names
                       if a.name.startswith(PREFIX + ".") and len(a.name.split(".")) > 2)
    return out


def graph() -> dict[str, set[str]]:
    mods = _modules()
    return {m: _imports(p, set(mods) - {""}) - {m} for m, p in mods.items()}


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Every elementary cycle found by a depth-first search (each reported once, from its least member)."""
    found: list[list[str]] = []

    def visit(start: str, node: str, path: list[str]) -> None:
        for nxt in sorted(g.get(node, ())):
            if nxt == start:
                found.append([*path, start])
            elif nxt > start and nxt not in path:
                visit(start, nxt, [*path, nxt])

    for start in sorted(g):
        visit(start, start, [start])
    return found


def test_the_cycle_finder_finds_a_deferred_cycle() -> None:
    # the shape of the old bug: a <-> b through a function-level import
    g = {"contentkeys": {"package_protect"}, "package_protect": {"contentkeys", "protect"}, "protect": set()}
    assert cycles(g) == [["contentkeys", "package_protect", "contentkeys"]]
    assert cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_no_import_cycle_inside_security() -> None:
    g = graph()
    assert "contentkeys" in g and "protected_read" in g["contentkeys"]  # the edge that used to close the cycle
    assert cycles(g) == []


def test_no_module_of_security_imports_its_facade() -> None:
    users = sorted(m for m, deps in graph().items() if m and "" in deps)
    assert users == []


def test_decryption_does_not_import_key_handling() -> None:
    # `protected_read` takes keys through the `itemkeys` protocols only
    g = graph()
    assert "contentkeys" not in g["protected_read"] and "itemkeys" in g["protected_read"]
    assert g["itemkeys"] == set()


@pytest.mark.parametrize("name", sorted(m for m in _modules() if m))
def test_module_stays_small(name: str) -> None:
    lines = len((PACKAGE / f"{name}.py").read_text().splitlines())
    assert lines <= MAX_LINES, f"arfsec/security/{name}.py has {lines} lines: split it by job"
