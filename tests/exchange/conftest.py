"""Fixtures for the exchange tests: converted packages cached per session, the Khronos validator."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from arfsec.exchange import ImportOptions, ImportResult, import_file

ROOT = Path(__file__).resolve().parents[2]
VALIDATOR = Path(os.environ.get("ARFSEC_GLTF_VALIDATOR", ROOT / ".tools" / "node_modules" / "gltf-validator"))
SCRIPT = Path(__file__).with_name("gltf_validate.js")

#: The real assets (SOURCES.md): name -> skinned?
GLTF_MODELS = ("SimpleMorph", "SimpleSkin", "RiggedSimple", "RiggedFigure")
SKINNED = ("SimpleSkin", "RiggedSimple", "RiggedFigure")
VRM_MODELS = ("VRMC_vrm_expressions_isBinary_Overrides", "VRMC_materials_mtoon_UV_Animation_Test")


@dataclass
class Converted:
    source: Path
    package: Path
    result: ImportResult


class Converter:
    """Imports each source once per session (the tests only read the packages)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.cache: dict[tuple[Path, ImportOptions], Converted] = {}

    def get(self, source: Path, options: ImportOptions | None = None) -> Converted:
        opts = options or ImportOptions(age=30)
        key = (source, opts)
        if key not in self.cache:
            out = self.root / f"{source.stem}-{len(self.cache)}.arf"
            self.cache[key] = Converted(source, out, import_file(source, out, options=opts))
        return self.cache[key]


@pytest.fixture(scope="session")
def converter(tmp_path_factory: pytest.TempPathFactory) -> Converter:
    return Converter(tmp_path_factory.mktemp("exchange"))


def model_path(gltf_dir: Path, name: str) -> Path:
    return gltf_dir / name / f"{name}.gltf"


def khronos_validate(files: list[Path]) -> list[dict[str, Any]]:
    """Reports of the Khronos glTF validator, or skip (with the reason) when it cannot run."""
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed: the Khronos glTF validator (npm gltf-validator) cannot run")
    if not (VALIDATOR / "package.json").is_file():
        pytest.skip(f"gltf-validator is not installed at {VALIDATOR} (make test installs it with npm)")
    proc = subprocess.run([node, str(SCRIPT), str(VALIDATOR), *map(str, files)], capture_output=True, text=True,
                          timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    reports: list[dict[str, Any]] = json.loads(proc.stdout)
    return reports


def errors_of(report: dict[str, Any]) -> list[dict[str, Any]]:
    return [m for m in report["issues"]["messages"] if m["severity"] == 0]
