"""Validate a whole package and report every problem (`arf validate`).

`Package.open` stops at the first fatal problem, which is right for a loader. A validator
should list everything it can: the container first (a hostile container ends the run,
since nothing inside it can be trusted), then the document, then each data item on its
own, then each asset/LOD as the loader would assemble it.

Each entry is inflated once per validation: entries read again (several data items slicing
one entry, an item every LOD loads) are kept after their first read until the run ends.

Protected items (ARF.md section 5) cannot be decoded without their key, so they are
reported as protected (`items_protected`, and `protected` lists each with its kid) and only
their structure is checked: the configuration's scheme, the header (magic, segment size) and
the exact protected size the header implies, which is what `byteLength` must declare. A LOD
that needs a protected item is counted in `lods_protected` instead of being loaded.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from arfsec.codec.gltf import load_gltf
from arfsec.codec.png import png_info
from arfsec.codec.tensor import decode_sparse_weights, decode_tensor
from arfsec.container.isobmff.detect import open_container
from arfsec.errors import ArfError, DocumentInvalid, Problem
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.model import DOCUMENT_ENTRY, DataItem, DataType, Mode, parse_document
from arfsec.package import Package, Source

__all__ = ["ValidationReport", "validate_package"]

ItemCheck = Callable[[bytes, DataItem, Limits], None]


@dataclass
class ValidationReport:
    path: str
    mode: Mode
    errors: list[Problem] = field(default_factory=list)
    warnings: list[Problem] = field(default_factory=list)
    entries: int = 0
    items_checked: int = 0
    lods_checked: int = 0
    streams_checked: int = 0
    items_protected: int = 0
    lods_protected: int = 0
    #: One row per protected item: {path, id, uri, configuration, scheme, kid}.
    protected: list[dict[str, Any]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.errors

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "mode": self.mode,
            "valid": self.ok,
            "entries": self.entries,
            "items_checked": self.items_checked,
            "lods_checked": self.lods_checked,
            "streams_checked": self.streams_checked,
            "items_protected": self.items_protected,
            "lods_protected": self.lods_protected,
            "protected": self.protected,
            "errors": [p.to_dict() for p in self.errors],
            "warnings": [p.to_dict() for p in self.warnings],
        }


def _problem(path: str, e: ArfError) -> Problem:
    return Problem(path, e.message, "error", e.code)


def _check_glb(data: bytes, item: DataItem, limits: Limits) -> None:
    gl = load_gltf(data, limits=limits, where=item.uri)
    for m in range(len(gl.json.get("meshes") or [])):
        gl.mesh_primitives(m)


def _check_texcoords(data: bytes, item: DataItem, path: str, report: ValidationReport, limits: Limits) -> bool:
    """A material texture reading a TEXCOORD set its primitive lacks: an error when strict (the
    Khronos validator refuses it), a warning when lenient (viewers fall back to set 0)."""
    from arfsec.codec._gltf_validate import texcoord_mismatches

    found = texcoord_mismatches(load_gltf(data, limits=limits, where=item.uri).json)
    for where, message in found:
        problem = Problem(f"{path} ({item.uri}) {where}", message, "error" if report.mode == "strict" else "warning",
                          "texcoord_missing")
        (report.errors if report.mode == "strict" else report.warnings).append(problem)
    return not (found and report.mode == "strict")


def _check_dense(data: bytes, item: DataItem, limits: Limits) -> None:
    decode_tensor(data, limits=limits, where=item.uri)


def _check_sparse(data: bytes, item: DataItem, limits: Limits) -> None:
    decode_sparse_weights(data, limits=limits, where=item.uri)


def _check_png(data: bytes, item: DataItem, limits: Limits) -> None:
    png_info(data)


def _check_jpeg(data: bytes, item: DataItem, limits: Limits) -> None:
    if not (data.startswith(b"\xff\xd8\xff") and data.rstrip(b"\x00").endswith(b"\xff\xd9")):
        raise ArfError(f"{item.uri}: not a JPEG (SOI/EOI markers missing)")


_ITEM_CHECKS: dict[str, ItemCheck] = {
    DataType.GLB: _check_glb,
    DataType.DENSE: _check_dense,
    DataType.SPARSE: _check_sparse,
    DataType.PNG: _check_png,
    DataType.JPEG: _check_jpeg,
}


def validate_package(
    source: Source, *, mode: Mode = "lenient", limits: Limits = DEFAULT_LIMITS
) -> ValidationReport:
    """Check everything; never raises for bad input (it becomes a problem in the report)."""
    name = os.fspath(source) if isinstance(source, (str, os.PathLike)) else "<bytes>"
    report = ValidationReport(name, mode)
    try:
        reader = open_container(source, limits=limits)
    except ArfError as e:
        report.errors.append(_problem("container", e))
        return report
    with reader:
        report.entries = len(reader.entries)
        try:
            reader.verify_layout()
        except ArfError as e:
            report.errors.append(_problem("container", e))
            return report
        if DOCUMENT_ENTRY not in reader:
            report.errors.append(Problem("container", f"no {DOCUMENT_ENTRY} entry", "error", "entry_not_found"))
            return report
        try:
            raw = reader.read(DOCUMENT_ENTRY)
            parsed = parse_document(raw, mode=mode, entry_names=set(reader.names()), limits=limits)
        except DocumentInvalid as e:
            report.errors.extend(e.problems)
            report.warnings.extend(e.warnings)
            return report
        except ArfError as e:
            report.errors.append(_problem(DOCUMENT_ENTRY, e))
            return report
        report.warnings.extend(parsed.warnings)
        doc = parsed.document
        pkg = Package(reader, doc, raw, list(parsed.warnings), mode)
        reader.keep_read(_read_again(pkg))
        try:
            item_ok = _check_items(pkg, report, limits)
            if item_ok:
                _check_lods(pkg, report, limits)
            covered = _check_streams(pkg, report, limits)
        finally:
            reader.release_kept()
        for n in pkg.unreferenced_entries():
            if n in covered:
                continue
            report.warnings.append(Problem(n, "entry is not a declared data item", "warning", "unreferenced_entry"))
    return report


def _read_again(pkg: Package) -> set[str]:
    """Entries this validation will read more than once: kept after their first read, so each is
    inflated (and CRC-checked) once, however many data items are slices of it.

    Reads are counted as the phases make them: one per data item, one per LOD that needs an
    item (each LOD is loaded), so only what is needed again is held.
    """
    reads: dict[str, int] = {}
    for item in pkg.document.data:
        reads[item.uri] = reads.get(item.uri, 0) + 1
    try:
        for asset in pkg.document.structure.assets:
            for li in range(len(asset.lods)):
                for item in pkg.index.lod_data_items(pkg.index.select(asset.id, li)):
                    reads[item.uri] = reads.get(item.uri, 0) + 1
    except ArfError:
        pass  # the LOD check reports it
    return {uri for uri, n in reads.items() if n > 1 and uri in pkg.reader}


def _check_items(pkg: Package, report: ValidationReport, limits: Limits) -> bool:
    ok = True
    for i, item in enumerate(pkg.document.data):
        path = f"$.data[{i}]"
        if item.uri.startswith(("http://", "https://")) or item.uri not in pkg.reader:
            continue
        info = pkg.reader.info(item.uri)
        if item.byteLength is not None and item.offset is None and item.byteLength != info.size:
            report.errors.append(Problem(f"{path}.byteLength",
                                         f"declares {item.byteLength} bytes; entry {item.uri!r} has {info.size}"))
            ok = False
            continue
        if item.protection is not None:
            # Encrypted bytes: only their structure can be checked without the key.
            ok = _check_protected(pkg, item, path, report, limits) and ok
            continue
        check = _ITEM_CHECKS.get(item.type)
        if check is None:
            continue
        try:
            data = pkg.read_item(item)
            check(data, item, limits)
        except ArfError as e:
            report.errors.append(_problem(f"{path} ({item.uri})", e))
            ok = False
        else:
            if item.type == DataType.GLB:
                ok = _check_texcoords(data, item, path, report, limits) and ok
        report.items_checked += 1
    return ok


def _check_protected(pkg: Package, item: DataItem, path: str, report: ValidationReport, limits: Limits) -> bool:
    """Report one protected item; check what needs no key (scheme, header or framing, exact size)."""
    # only packages with protected items need these
    from arfsec.security.cenc import SCHEME as CENC
    from arfsec.security.cenc import cenc_layout
    from arfsec.security.protect import SCHEME, parse_header
    from arfsec.security.protected_read import SCHEMES

    config = pkg.index.protections.get(item.protection) if item.protection is not None else None
    scheme = config.scheme if config is not None else None
    report.items_protected += 1
    report.protected.append({"path": path, "id": item.id, "uri": item.uri, "configuration": item.protection,
                             "scheme": scheme, "kid": config.kid if config is not None else None})
    if config is None:
        return False  # a dangling configuration is a document error, already reported
    if scheme not in SCHEMES:
        report.warnings.append(Problem(f"{path}.protection", f"protection scheme {str(scheme)[:64]!r} is not "
                                       f"{SCHEME} or {CENC}; {item.uri} cannot be checked", "warning",
                                       "unknown_scheme"))
        return True
    info = pkg.reader.info(item.uri)
    start = item.offset or 0
    total = item.byteLength if item.byteLength is not None else info.size - start
    try:
        if start + total > info.size:
            raise ArfError(f"declares bytes {start}..{start + total} of a {info.size}-byte entry")
        if scheme == CENC:  # the whole stream's framing (its samples' heads are clear)
            cenc_layout(pkg.read_item(item), limits=limits)
        else:
            head = (pkg.reader.read_range(item.uri, start, start + min(total, 28)) if info.is_stored
                    else pkg.reader.read(item.uri)[start : start + 28])
            parse_header(head, total)
    except ArfError as e:
        report.errors.append(_problem(f"{path} ({item.uri})", e))
        return False
    return True


def _check_streams(pkg: Package, report: ValidationReport, limits: Limits) -> set[str]:
    """Every stored stream against the package's sets, then `animations/index.json`.

    Declared `application/mpeg.arf.aau` items and libarf's undeclared `animations/*.bin` are
    decoded whole; problems name the entry and their messages the byte offset. Returns the
    entries these checks account for, which are not reported as unreferenced.
    """
    from arfsec.tracks import check_stored_streams  # tracks builds on the loader, as _check_lods does

    found = check_stored_streams(pkg, mode=report.mode, limits=limits)
    report.errors.extend(found.errors)
    report.warnings.extend(found.warnings)
    report.streams_checked = found.checked
    return found.covered


def _check_lods(pkg: Package, report: ValidationReport, limits: Limits) -> None:
    from arfsec.avatar import Avatar  # the loader composes the layers this module checks

    for ai, asset in enumerate(pkg.document.structure.assets):
        for li, lod in enumerate(asset.lods):
            if any(pkg.index.data_item(d.id) and d.protection is not None for d in pkg.index.lod_data_items(
                    pkg.index.select(asset.id, li))):
                report.lods_protected += 1  # needs keys to load; its clear items were checked above
                continue
            try:
                avatar = Avatar.load(pkg, asset=asset.id, lod=li, limits=limits)
            except ArfError as e:
                report.errors.append(_problem(f"$.structure.assets[{ai}].lods[{li}] ({lod.name})", e))
                continue
            report.lods_checked += 1
            known = {(w.path, w.message) for w in report.warnings}
            report.warnings.extend(w for w in avatar.warnings if (w.path, w.message) not in known)
