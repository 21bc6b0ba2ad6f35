"""three.js, served from the copy `make tools` installs with npm (`.tools/node_modules/three`,
version pinned in the Makefile); never from a CDN.

Only `.js` files under `build/` and `examples/jsm/` are served, by a path checked part by part
(no `..`, no hidden names, resolved inside the package). The example modules import the bare
name `'three'`, which browsers resolve only through an import map (an inline script, which
the Content-Security-Policy forbids), so it is rewritten to this app's URL of
`build/three.module.js` as the file is served.

Where the copy is: `ARFSEC_THREE_DIR` when set (a directory without three.js there means none),
else `.tools/node_modules/three` in the source checkout
(beside `registry/`), else the current directory's. Missing: the package page says so and shows
the PNG previews instead.
"""

from __future__ import annotations

import functools
import os
import re
from pathlib import Path

__all__ = ["PREFIX", "three_dir", "three_file", "three_version"]

PREFIX = "/-/three/"
_BARE = re.compile(rb"""(from\s*|import\s*\(\s*|import\s+)(['"])three\2""")
_PART = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")


def three_dir() -> Path | None:
    if os.environ.get("ARFSEC_THREE_DIR"):  # set: that copy or none
        candidates = [Path(os.environ["ARFSEC_THREE_DIR"])]
    else:
        candidates = [Path(__file__).resolve().parents[2] / ".tools" / "node_modules" / "three",
                      Path.cwd() / ".tools" / "node_modules" / "three"]
    for c in candidates:
        if (c / "build" / "three.module.js").is_file():
            return c
    return None


def three_version() -> str | None:
    import json

    d = three_dir()
    if d is None:
        return None
    try:
        return str(json.loads((d / "package.json").read_text())["version"])
    except (OSError, ValueError, KeyError):
        return None


@functools.lru_cache(maxsize=64)
def _load(root: str, rel: str) -> bytes | None:
    base = Path(root)
    path = (base / rel).resolve()
    if not path.is_file() or base.resolve() not in path.parents:
        return None
    data = path.read_bytes()
    return _BARE.sub(lambda m: m.group(1) + m.group(2) + f"{PREFIX}build/three.module.js".encode() + m.group(2), data)


def three_file(rel: str) -> bytes | None:
    """The bytes of one served module (bare imports rewritten), or None."""
    parts = rel.split("/")
    if not rel.endswith(".js") or len(parts) > 6 or not all(_PART.fullmatch(p) and ".." not in p for p in parts):
        return None
    if not (parts[0] == "build" or parts[:2] == ["examples", "jsm"]):
        return None
    root = three_dir()
    return None if root is None else _load(str(root), rel)
