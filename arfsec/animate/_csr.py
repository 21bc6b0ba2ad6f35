"""scipy's CSR product kernels (`csr_matvec`, `csr_matvecs`), without importing `scipy.sparse`.

The numpy skinning backend needs only these two C loops of scipy's `_sparsetools` extension.
Importing them the ordinary way runs `scipy.sparse/__init__`, whose array-API layer walks
numpy's namespace and so imports `numpy.f2py`, `numpy.testing` and `importlib.metadata`:
~300 ms of every `arf animate` on this machine, against 0.4 ms to load the extension file
itself. The file is found from scipy's package path, without executing the package, and
loaded under its own name, so a later `import scipy.sparse` finds the same module.

Any surprise (no scipy, a scipy that moved or renamed the extension, a loader error) falls
back to the ordinary import, and then to None, where the callers use scipy's public operators.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

__all__ = ["csr_matvec", "csr_matvecs"]

_NAME = "scipy.sparse._sparsetools"


def _from_file() -> ModuleType | None:
    if _NAME in sys.modules:
        return sys.modules[_NAME]
    scipy = importlib.util.find_spec("scipy")  # finds the package without executing it
    for base in (scipy.submodule_search_locations or []) if scipy is not None else []:
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            path = str(Path(base) / "sparse" / f"_sparsetools{suffix}")
            if not Path(path).is_file():
                continue
            loader = importlib.machinery.ExtensionFileLoader(_NAME, path)
            spec = importlib.util.spec_from_file_location(_NAME, path, loader=loader)
            if spec is None:
                return None
            module = importlib.util.module_from_spec(spec)
            loader.exec_module(module)
            return module
    return None


def _load() -> tuple[Any, Any]:
    try:
        module = _from_file()
        if module is not None:
            return module.csr_matvec, module.csr_matvecs
    except (ImportError, OSError, AttributeError):
        pass
    try:
        from scipy.sparse import _sparsetools
    except ImportError:  # pragma: no cover - an older or future scipy
        return None, None
    return getattr(_sparsetools, "csr_matvec", None), getattr(_sparsetools, "csr_matvecs", None)


#: `csr_matvec(n_row, n_col, Ap, Aj, Ax, Xx, Yx)`: Yx += A @ Xx; and `csr_matvecs(n_row, n_col,
#: n_vecs, Ap, Aj, Ax, Xx, Yx)`: Yx [n_row, n_vecs] += A @ Xx [n_col, n_vecs]; None if unavailable.
csr_matvec, csr_matvecs = _load()
