"""Public names loaded on first use (PEP 562), for package `__init__` modules.

`import arfsec` and `arf --help` must not import numpy, pydantic or the protection code, so a
package re-exports its verbs by name and imports the defining module when a name is first
read; the value is then cached in the package's globals, and later reads cost nothing.

Example (in a package's `__init__.py`):

    __getattr__, __dir__ = lazy_exports(__name__, globals(), {"Avatar": "arfsec.avatar"})

A target `"module:attr"` exports `module.attr` under another public name (for a name that
would be too vague at the top level, e.g. `"parse_strict_json": "arfsec._internal.strictjson:loads"`).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(package: str, namespace: dict[str, Any],
                 exports: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The module-level `__getattr__` and `__dir__` for `exports` (public name -> module)."""

    def getattr_(name: str) -> Any:
        target = exports.get(name)
        if target is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module, _, attr = target.partition(":")
        value = getattr(importlib.import_module(module), attr or name)
        namespace[name] = value
        return value

    def dir_() -> list[str]:
        return sorted(set(namespace) | set(exports))

    return getattr_, dir_
