"""Hardened zip container for ARF packages: a validating lazy reader, a deterministic writer
and a safe extractor (ARF.md section 4, SECURITY.md section 7).

The implementation lives in `reader`, `writer`, `extract`, `inplace` (tail rewrites under a
rollback journal) and `received` (STORED entries hashed while a package arrives, so its
verification need not read them again); this module is the stable surface.

Example:

    from arfsec.container import ZipReader, write_package

    write_package("avatar.arf", {"arf.json": doc, "meshes/body.glb": glb})
    with ZipReader("avatar.arf") as zr:
        doc = zr.read("arf.json")
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from arfsec.container.extract import safe_extract
from arfsec.container.inplace import Recovery, recover
from arfsec.container.reader import EntryInfo, ZipReader
from arfsec.container.received import RangeDigest, ReceivedScanner
from arfsec.container.rewrite import PackageRewrite, RewriteOutcome
from arfsec.container.writer import SECURITY_PREFIX, ZipWriter, canonical_order, write_package
from arfsec.limits import DEFAULT_LIMITS, Limits

if TYPE_CHECKING:
    from arfsec.container.isobmff.reader import IsobmffReader


def open_container(source: Any, *, limits: Limits = DEFAULT_LIMITS) -> ZipReader | IsobmffReader:
    """The validated reader of `source`'s container, told by its first bytes (format decision
    I7): a `ZipReader`, or an `IsobmffReader` for the ISOBMFF form (imported only then)."""
    from arfsec.container.isobmff.detect import open_container as open_either

    return open_either(source, limits=limits)


__all__ = [
    "SECURITY_PREFIX",
    "EntryInfo",
    "PackageRewrite",
    "RangeDigest",
    "ReceivedScanner",
    "Recovery",
    "RewriteOutcome",
    "ZipReader",
    "ZipWriter",
    "canonical_order",
    "open_container",
    "recover",
    "safe_extract",
    "write_package",
]
