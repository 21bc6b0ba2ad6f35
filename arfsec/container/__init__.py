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

from arfsec.container.extract import safe_extract
from arfsec.container.inplace import Recovery, recover
from arfsec.container.reader import EntryInfo, ZipReader
from arfsec.container.received import RangeDigest, ReceivedScanner
from arfsec.container.rewrite import PackageRewrite, RewriteOutcome
from arfsec.container.writer import SECURITY_PREFIX, ZipWriter, canonical_order, write_package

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
    "recover",
    "safe_extract",
    "write_package",
]
