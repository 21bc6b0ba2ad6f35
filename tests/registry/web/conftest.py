"""Fixtures of the page tests: on the registry tests' shared server (each engine pair), the
small sample, a hostile-metadata package and a protected-LOD package, published once."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.registry import helpers
from tests.registry.web import packages


@dataclass
class Published:
    sample: str
    hostile: str
    protected: str
    owner: str


@pytest.fixture(scope="session")
def published(server, publisher, sample_package: Path, tmp_path_factory: pytest.TempPathFactory) -> Published:
    tmp = tmp_path_factory.mktemp("web-packages")
    owner = helpers.unique("x").split("/")[0]
    names = Published(f"{owner}/sample", f"{owner}/hostile", f"{owner}/locked", owner)
    packages.publish(publisher, sample_package, tmp, names.sample)
    packages.publish(publisher, packages.hostile(sample_package, tmp / "hostile.arf"), tmp, names.hostile)
    packages.publish(publisher, packages.protected(sample_package, tmp / "locked.arf"), tmp, names.protected)
    return names
