"""Shared fixtures. `../shared/` (specs, real assets, vectors) is optional: tests that need it
skip with a reason when a clone stands alone."""

from __future__ import annotations

import io
import os
from pathlib import Path

import pytest

import tests._hypothesis  # noqa: F401 (loads the profile named by HYPOTHESIS_PROFILE)

ROOT = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("ARFSEC_SHARED", ROOT.parent / "shared"))


def _quiet_reset_peers() -> None:
    """The tests' stdlib HTTP servers (fake registries, hostile sites) see clients hang up on
    purpose (cut downloads, refused redirects): a peer that reset or closed the connection is
    not an error worth a traceback in the CI log. Every other server error still prints."""
    import socketserver
    import sys

    original = socketserver.BaseServer.handle_error

    def handle_error(self: socketserver.BaseServer, request: object, client_address: object) -> None:
        if isinstance(sys.exc_info()[1], ConnectionResetError | BrokenPipeError):
            return
        original(self, request, client_address)  # type: ignore[arg-type]

    socketserver.BaseServer.handle_error = handle_error  # type: ignore[method-assign]


_quiet_reset_peers()


def shared_path(*parts: str) -> Path:
    """Path inside ../shared, or skip the calling test when it is not there."""
    p = SHARED.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"{p} not present (../shared is optional for a standalone clone)")
    return p


@pytest.fixture
def vectors_dir() -> Path:
    return shared_path("vectors")


@pytest.fixture
def gltf_dir() -> Path:
    return shared_path("data", "gltf")


@pytest.fixture
def vrm_dir() -> Path:
    return shared_path("data", "vrm")


@pytest.fixture(scope="session")
def animated_sample(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small sample avatar with its stored tracks (face "smile", body "wave" and "dance")."""
    from arfsec.sample.build import SampleOptions, generate_sample

    path = tmp_path_factory.mktemp("animated-sample") / "avatar.arf"
    generate_sample(path, SampleOptions(vertices=600, seed=4, animation=True))
    return path


@pytest.fixture(scope="session")
def small_sample(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A complete sample avatar, small enough to build once per test session (~0.1 s)."""
    from arfsec.sample.build import SampleOptions, generate_sample

    path = tmp_path_factory.mktemp("sample") / "avatar.arf"
    generate_sample(path, SampleOptions(vertices=3000, seed=3))
    return path


class CountingFile(io.RawIOBase):
    """A seekable file that counts the bytes handed out, to prove partial access."""

    def __init__(self, data: bytes) -> None:
        self._buf = io.BytesIO(data)
        self.bytes_read = 0
        self.reads = 0
        self.seeks = 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = 0) -> int:
        self.seeks += 1
        return self._buf.seek(offset, whence)

    def tell(self) -> int:
        return self._buf.tell()

    def readinto(self, b) -> int:  # type: ignore[no-untyped-def]
        n = self._buf.readinto(b)
        self.bytes_read += n
        self.reads += 1
        return n


_SLOW = {line.strip() for line in (Path(__file__).parent / "slow_tests.txt").read_text().splitlines()
         if line.strip() and not line.startswith("#")}


# Fixtures of tests/registry/conftest.py that start `arf registry serve` processes: the session
# server costs 10-25 s of start-up per xdist worker and engine pair (measured under load), so a
# test that uses one is slow whatever its own duration. In-process registry tests stay fast.
_SERVER_FIXTURES = frozenset({"server", "publisher", "fresh"})


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark slow the tests listed in tests/slow_tests.txt (by node id, parameters aside) and the
    tests that start a registry server."""
    for item in items:
        uses_server = "tests/registry/" in item.nodeid and _SERVER_FIXTURES & set(getattr(item, "fixturenames", ()))
        if item.nodeid.split("[")[0] in _SLOW or uses_server:
            item.add_marker(pytest.mark.slow)
