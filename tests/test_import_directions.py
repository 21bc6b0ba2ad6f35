"""The import directions of docs/architecture.md, checked on every `import` in arfsec (function
bodies and TYPE_CHECKING blocks included): a module imports only its own area or an area of a
lower level. The table below is the one in the docs; change both together."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "arfsec"

LEVELS: dict[str, int] = {
    "errors": 1, "limits": 1, "_internal": 1,
    "model": 2, "container": 2, "codec": 2, "stream": 2,
    "animate": 3, "framesink": 3, "docschema": 3,
    "package": 4,
    "security": 5, "policy": 5,
    "avatar": 6, "preview": 6,
    "tracks": 7, "animator": 7,
    "validate": 8, "sample": 8,
    "exchange": 9, "playback": 9, "client": 9,
    "cli": 10, "__main__": 10,
}
# `arfsec/__init__.py` is the facade: it re-exports lazily from every level; only the CLI
# (a client of the public API) imports it.
FACADE = "__init__"
SAME_LEVEL = {("_internal", "errors"), ("_internal", "limits"), ("__main__", "cli")}


def _area(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] != "arfsec":
        return None
    return parts[1] if len(parts) > 1 else FACADE


def _edges() -> list[tuple[str, str, str]]:
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        module = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        src = _area(module)
        assert src is not None
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
                if node.module == "arfsec":  # `from arfsec import X` is the facade, or a subpackage
                    names = [f"arfsec.{a.name}" if f"{a.name}" in LEVELS else "arfsec" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for name in names:
                dst = _area(name)
                if dst is not None and dst != src:
                    out.append((str(path.relative_to(ROOT)), src, dst))
    return out


def test_every_area_has_a_level() -> None:
    areas = {p.stem if p.is_file() else p.name for p in PACKAGE.iterdir()
             if (p.suffix == ".py" or (p.is_dir() and (p / "__init__.py").exists()))}
    assert areas - {FACADE} == set(LEVELS)


def test_imports_go_down_only() -> None:
    bad = []
    for path, src, dst in _edges():
        if src == FACADE:
            continue
        if dst == FACADE:
            if src != "cli":
                bad.append(f"{path}: imports the arfsec facade (import the module itself)")
        elif (src, dst) in SAME_LEVEL:
            continue
        elif LEVELS[dst] >= LEVELS[src]:
            bad.append(f"{path}: {src} (level {LEVELS[src]}) imports {dst} (level {LEVELS[dst]})")
    assert not bad, "\n".join(bad)


def test_the_docs_hold_the_same_table() -> None:
    text = (ROOT / "docs" / "architecture.md").read_text()
    section = text[text.index("## Import directions"):text.index("## Where checks happen")]
    documented: dict[str, int] = {}
    for level, names in re.findall(r"^(\d+)\. ([^:]+):", section, re.M):
        for name in re.findall(r"`([a-z_]+)`", names):
            documented[name] = int(level)
    assert documented == LEVELS


# --- Public API (docs/architecture.md "Public API") -----------------------------------------
# The modules a client of arfsec may import: the facade, the two leaf modules every error and
# bound comes from, and the surface (`__init__`) of the documented public subpackages.
PUBLIC_MODULES = frozenset({
    "arfsec", "arfsec.errors", "arfsec.limits",
    "arfsec.client", "arfsec.container", "arfsec.exchange", "arfsec.model", "arfsec.policy",
    "arfsec.security", "arfsec.stream", "arfsec.tracks",
})
# consumer (files under ROOT) -> what it may import of arfsec besides PUBLIC_MODULES
CLIENTS: dict[str, str] = {
    "arfsec/cli": "arfsec.cli",  # its own helpers (`arfsec/cli/_*.py`) import each other
    "registry": "",
}


def _arfsec_imports(path: Path) -> list[str]:
    """Every arfsec module `path` imports (function bodies and TYPE_CHECKING included);
    `from arfsec import X` names the subpackage X when X is one, else the facade."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "arfsec":
                found += [f"arfsec.{a.name}" if (PACKAGE / a.name).is_dir() or (PACKAGE / f"{a.name}.py").exists()
                          else "arfsec" for a in node.names]
            else:
                found.append(node.module)
        elif isinstance(node, ast.Import):
            found += [a.name for a in node.names]
    return [m for m in found if m == "arfsec" or m.startswith("arfsec.")]


def _private_imports(paths: list[Path], own: str) -> list[str]:
    bad = []
    for path in paths:
        for module in _arfsec_imports(path):
            if module in PUBLIC_MODULES or (own and (module == own or module.startswith(own + "."))):
                continue
            bad.append(f"{path.name}: imports {module}, which is not public API")
    return bad


def test_clients_import_the_public_api_only() -> None:
    bad = [line for consumer, own in CLIENTS.items()
           for line in _private_imports(sorted((ROOT / consumer).rglob("*.py")), own)]
    assert not bad, "\n".join(bad)


def test_the_public_api_check_catches_a_deep_import(tmp_path: Path) -> None:
    """The check above can fail: a module importing `arfsec.security.keystore` is reported."""
    probe = tmp_path / "probe_cmds.py"
    probe.write_text("from arfsec.security.keystore import Keystore\nfrom arfsec import Package, security\n"
                     "from arfsec.cli._output import out\nimport arfsec._internal.atomic\n")
    assert _private_imports([probe], "arfsec.cli") == [
        "probe_cmds.py: imports arfsec.security.keystore, which is not public API",
        "probe_cmds.py: imports arfsec._internal.atomic, which is not public API"]


def test_the_docs_list_the_same_public_modules() -> None:
    text = (ROOT / "docs" / "architecture.md").read_text()
    line = next(x for x in text[text.index("## Public API"):].splitlines() if x.startswith("Public modules:"))
    assert set(re.findall(r"`(arfsec[a-z_.]*)`", line)) == PUBLIC_MODULES


def test_every_public_name_resolves() -> None:
    """A re-export that points at a moved name fails here, not in a user's hands."""
    import importlib

    for module in sorted(PUBLIC_MODULES):
        mod = importlib.import_module(module)
        for name in getattr(mod, "__all__", []):
            assert getattr(mod, name) is not None, f"{module}.{name}"
