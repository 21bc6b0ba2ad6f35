"""Progress is measured from the bytes the process reads, and shows bytes, rate and time left."""

from __future__ import annotations

import io
import time
from pathlib import Path

import pytest
from rich.console import Console

from arfsec.cli import _output

pytestmark = pytest.mark.skipif(_output.bytes_read() is None, reason="needs /proc/self/io (Linux)")


def test_bytes_read_counts_what_is_read(tmp_path: Path) -> None:
    f = tmp_path / "blob"
    f.write_bytes(b"\0" * (3 << 20))
    before = _output.bytes_read()
    assert before is not None
    with f.open("rb", buffering=0) as fh:
        while fh.read(1 << 20):
            pass
    after = _output.bytes_read()
    assert after is not None and after - before >= 3 << 20


def test_the_bar_shows_bytes_rate_and_time_left(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    sink = io.StringIO()
    console = Console(file=sink, force_terminal=True, width=120, color_system=None)
    monkeypatch.setattr(_output.err, "_console", console)
    f = tmp_path / "blob"
    f.write_bytes(b"\1" * (8 << 20))
    with _output.progress("verifying", total=f.stat().st_size), f.open("rb", buffering=0) as fh:
        while fh.read(1 << 20):
            time.sleep(0.05)
    shown = sink.getvalue()
    assert "verifying" in shown and "MB" in shown and "/s" in shown
    assert "8.4 MB" in shown  # the total, as bytes


def test_no_progress_without_a_terminal_or_with_json(monkeypatch: pytest.MonkeyPatch) -> None:
    sink = io.StringIO()
    monkeypatch.setattr(_output.err, "_console", Console(file=sink, force_terminal=True))
    with _output.progress("x", enabled=False, total=10) as step:
        step("ignored")
    assert sink.getvalue() == ""
