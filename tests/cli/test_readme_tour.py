"""The README tour runs as written, so it can never drift from the CLI again.

Every ```sh block of README.md is run, in order, as one `bash -euo pipefail` script, in a
temporary directory laid out like a fresh clone: a `.venv` (this interpreter's), no
`../shared`, no `~/.arfsec`, and stdin not a terminal. The tour must create every file it
uses and must not overwrite one it made (checked: no command's output path repeats).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[2] / "README.md"
BLOCK = re.compile(r"^```sh\n(.*?)^```", re.S | re.M)


def tour_script() -> str:
    return "\n".join(m.group(1) for m in BLOCK.finditer(README.read_text()))


def test_the_tour_has_its_blocks() -> None:
    script = tour_script()
    for needed in ("arf sample", "ARFSEC_PASSPHRASE", ".venv/bin/activate", "arf keys export", "bob.json",
                   "grin.json", "arf trust add", "arf verify"):
        assert needed in script


def test_the_tour_never_overwrites_its_own_files() -> None:
    outputs = re.findall(r"(?:-o|>)\s+(\S+)", tour_script())
    assert len(outputs) == len(set(outputs)), sorted(o for o in outputs if outputs.count(o) > 1)


@pytest.mark.slow
def test_the_readme_tour_runs_on_a_fresh_clone(tmp_path: Path) -> None:
    clone = tmp_path / "arfsec"
    (clone / ".venv" / "bin").mkdir(parents=True)
    bindir = Path(sys.executable).parent
    for tool in ("arf", "python"):
        (clone / ".venv" / "bin" / tool).symlink_to(bindir / tool)
    (clone / ".venv" / "bin" / "activate").write_text(f'export PATH="{clone / ".venv" / "bin"}:$PATH"\n')
    assert not (tmp_path / "shared").exists()
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path / "home"), "LANG": "C.UTF-8",
           "ARFSEC_SHARED": str(tmp_path / "shared")}
    res = subprocess.run(["bash", "-euo", "pipefail", "-c", tour_script()], cwd=clone, env=env,
                         stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=900, check=False)
    assert res.returncode == 0, f"stdout:\n{res.stdout[-4000:]}\nstderr:\n{res.stderr[-4000:]}"
    assert "Traceback" not in res.stderr
    tour = clone / "tour"
    for made in ("avatar.arf", "again.arf", "model.glb", "imported.arf", "grin.aau", "grinning.arf", "wave.npz",
                 "alice.pub.pem", "protected.arf", "clear.arf"):
        assert (tour / made).is_file(), made
    assert "verified and trusted" in res.stdout
    assert not (tmp_path / "home" / ".arfsec").exists()  # the user's own keystore is never touched
    assert os.listdir(tour / "previews")
