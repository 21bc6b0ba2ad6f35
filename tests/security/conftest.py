from __future__ import annotations

from pathlib import Path

import pytest

from tests.security.helpers import signed_copy


@pytest.fixture(autouse=True)
def _isolated_home(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Every test gets its own ARFSEC_HOME: never the developer's real keys, trust store or pins."""
    home = tmp_path_factory.mktemp("arfsec-home")
    monkeypatch.setenv("ARFSEC_HOME", str(home))
    monkeypatch.delenv("ARFSEC_PASSPHRASE", raising=False)
    return home


@pytest.fixture
def signed(small_sample: Path, tmp_path: Path) -> Path:
    """A copy of the sample avatar signed by alice, in a directory of its own."""
    d = tmp_path / "pkg"
    d.mkdir()
    return signed_copy(small_sample, d / "avatar.arf")
