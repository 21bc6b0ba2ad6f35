"""Package commands: inspect, validate, pack, unpack, cat, recover, schema."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from arfsec.cli import _typed as cli
from arfsec.cli._output import emit_json, err, human_size, out, progress, size_of
from arfsec.cli._paths import input_dir, input_file, input_file_or_url, output_dir, output_file

JSON_OPT = cli.Option(False, "--json", help="Machine-readable output on stdout.")
TRUST_OPT = cli.Option([], "--trust", help="Use the package only through verification against this key "
                         "(keystore name, a path holding a '/', or a key URI); every entry read is checked "
                         "against the signed manifest. Repeatable.")
TRUST_FILE_OPT = cli.Option([], "--trust-file", help="As --trust, a public key file (PEM/JWK). Repeatable.")
TRUST_STORE_OPT = cli.Option(None, "--trust-store", help="As --trust, every key in this directory.")


def _trust(trust: list[str], trust_files: list[Path], trust_store: Path | None) -> Any:
    """The trust policy the options give, or None when none was given (unverified use)."""
    if not (trust or trust_files or trust_store):
        return None
    from arfsec.cli.security_cmds import _trust_policy

    return _trust_policy(trust, trust_store, 1, trust_files)


def _summary(pkg: Any) -> dict[str, Any]:
    """What `inspect` shows: read from the central directory and arf.json only."""
    doc = pkg.document
    ix = pkg.index
    size_of = {e.name: e.size for e in pkg.reader.entries}
    protections = {p.id: p for p in doc.structure.protectionConfigurations or []}

    def item_row(item: Any) -> dict[str, Any]:
        row = {"id": item.id, "name": item.name, "type": item.type, "uri": item.uri,
               "size": size_of.get(item.uri)}
        if item.protection is not None:
            pc = protections.get(item.protection)
            row["protection"] = {"id": item.protection, "scheme": pc.scheme if pc else None,
                                 "kid": pc.kid if pc else None}
        return row

    assets = []
    for ai, a in enumerate(doc.structure.assets):
        lods = []
        for li, lod in enumerate(a.lods):
            sel = ix.select(a.id, li)
            items = ix.lod_data_items(sel)
            lods.append({
                "name": lod.name,
                "meshes": [{"id": m, "name": getattr(ix.meshes.get(m), "name", None)} for m in lod.meshes],
                "skins": lod.skins, "skeletons": lod.skeletons, "blendshapeSets": lod.blendshapeSets,
                "landmarkSets": lod.landmarkSets, "textureSets": lod.textureSets,
                "items": [item_row(i) for i in items],
                "bytes": sum(size_of.get(i.uri, 0) for i in items),
                "protected_items": sum(1 for i in items if i.protection is not None),
            })
        assets.append({"index": ai, "id": a.id, "name": a.name, "isMain": bool(a.isMain), "lods": lods})
    c = doc.components
    counts = {k: len(getattr(c, k) or []) for k in ("nodes", "skeletons", "skins", "meshes", "blendshapeSets",
                                                    "landmarkSets", "textureSets", "mappings")}
    skel_sizes = {s.id: len(s.joints) for s in c.skeletons or []}
    shape_counts = {b.id: len(b.shapes) for b in c.blendshapeSets or []}
    lic = doc.metadata.license
    pre = doc.preamble
    return {
        "metadata": {"name": doc.metadata.name, "id": doc.metadata.id, "age": doc.metadata.age,
                     "gender": doc.metadata.gender, **doc.metadata.unknown_members()},
        "license": lic.model_dump(mode="json", exclude_none=True) if lic else None,
        "preamble": {
            "signature": pre.signature, "version": pre.version,
            "supportedAnimations": pre.supportedAnimations.model_dump(mode="json", exclude_none=True)
            if pre.supportedAnimations else None,
            "authenticationFeatures": {
                "publicKeyUri": pre.authenticationFeatures.publicKeyUri,
                "face": pre.authenticationFeatures.faceFeatures is not None,
                "voice": pre.authenticationFeatures.voiceFeatures is not None,
            } if pre.authenticationFeatures else None,
        },
        "components": counts,
        "skeleton_joints": skel_sizes,
        "blendshape_counts": shape_counts,
        "assets": assets,
        # What is protected and by what: scheme, kid, who holds a wrapped key (key ids, which
        # are public), the licence endpoint, and every item under the configuration (in or
        # outside any LOD: tracks too).
        "protection": [p.model_dump(mode="json", exclude_none=True, exclude={"wrappedKeys"})
                       | {"recipients": len(p.wrappedKeys or []),
                          "recipient_keyids": [w.recipient for w in p.wrappedKeys or []],
                          "items": [{"id": d.id, "uri": d.uri} for d in doc.data if d.protection == p.id]}
                       for p in protections.values()],
        "entries": [{"name": e.name, "size": e.size, "compressed": e.compressed_size,
                     "method": "deflate" if e.method == 8 else "store"} for e in pkg.reader.entries],
        "total_size": sum(e.size for e in pkg.reader.entries),
        "warnings": [w.to_dict() for w in pkg.warnings],
    }


def _render_inspect(path: str | Path, s: dict[str, Any]) -> None:
    from rich.tree import Tree

    md = s["metadata"]
    tree = Tree(f"[bold]{md['name']}[/]  id={md['id']}  age={md['age']}  gender={md['gender']}")
    pre = s["preamble"]
    anim = pre["supportedAnimations"] or {}
    anims = tree.add(f"ARF {pre['version']} · animations")
    for k, v in anim.items():
        if v:
            anims.add(f"{k}: {', '.join(v)}")
    if pre["authenticationFeatures"]:
        af = pre["authenticationFeatures"]
        mods = [m for m in ("face", "voice") if af[m]]
        tree.add(f"authenticationFeatures: {', '.join(mods) or 'none'} → {af['publicKeyUri']}")
    extra = {k: v for k, v in md.items() if k not in ("name", "id", "age", "gender")}
    if extra:  # authors, version, source, ... (VRM meta and the importer's provenance)
        more = tree.add("metadata")
        for k, v in extra.items():
            shown = ", ".join(map(str, v)) if isinstance(v, list) else (
                ", ".join(f"{a}={b}" for a, b in v.items()) if isinstance(v, dict) else v)
            more.add(f"{k}: {shown}")
    if s["license"]:
        lic = tree.add("license (VRM vocabulary)")
        for k, v in s["license"].items():
            lic.add(f"{k}: {v}")
    comps = tree.add("components")
    comps.add(", ".join(f"{k} {v}" for k, v in s["components"].items() if v))
    for sid, n in s["skeleton_joints"].items():
        comps.add(f"skeleton {sid}: {n} joints")
    for bid, n in s["blendshape_counts"].items():
        comps.add(f"blendshape set {bid}: {n} shapes")
    for a in s["assets"]:
        at = tree.add(f"asset {a['id']} [bold]{a['name']}[/]" + (" (main)" if a["isMain"] else ""))
        for lod in a["lods"]:
            prot = f", {lod['protected_items']} protected" if lod["protected_items"] else ""
            lt = at.add(f"LOD [cyan]{lod['name']}[/]: {len(lod['items'])} items, {human_size(lod['bytes'])}{prot}")
            for m in lod["meshes"]:
                lt.add(f"mesh {m['id']} {m['name']}")
            for key in ("skins", "skeletons", "blendshapeSets", "landmarkSets", "textureSets"):
                if lod[key]:
                    lt.add(f"{key}: {lod[key]}")
            for it in lod["items"]:
                if it.get("protection"):
                    p = it["protection"]
                    lt.add(f"[yellow]protected[/] {it['uri']} ({p['scheme']}, kid {p['kid']})")
    for p in s["protection"]:
        pt = tree.add(f"protection {p['id']}: {p['scheme']} kid={p['kid']} recipients={p['recipients']}"
                      + (f" keyUri={p['keyUri']}" if p.get("keyUri") else ""))
        for keyid in p["recipient_keyids"]:
            pt.add(f"wrapped to {keyid}")
        items = p["items"]
        shown = ", ".join(it["uri"] for it in items[:4]) + (f", ... ({len(items)} items)" if len(items) > 4 else "")
        pt.add(f"protects {shown or 'no item'}")
    tree.add(f"{len(s['entries'])} entries, {human_size(s['total_size'])}")
    out.print(f"[bold]{path}[/]")
    out.print(tree)
    for w in s["warnings"]:
        err.print(f"[yellow]warning:[/] {w['path']}: {w['message']}")


@contextmanager
def _source(arg: str) -> Iterator[Any]:
    """A local path, or an http(s) URL read by Range requests (only the bytes needed)."""
    if arg.startswith(("https://", "http://")):
        from arfsec.client import HttpRangeFile

        with HttpRangeFile(arg) as f:
            yield f
    else:
        yield Path(arg)


def inspect(path: str = cli.Argument(..., callback=input_file_or_url,
                                       help="Package to inspect: a path or an http(s) URL."),
            as_json: bool = JSON_OPT) -> None:
    """Show assets, LODs, components, sizes, protection and warnings (reads only the index)."""
    from arfsec import Package

    with _source(path) as source, Package.open(source) as pkg:
        s = _summary(pkg)
    if as_json:
        emit_json({"ok": True, "path": path, **s})
    else:
        _render_inspect(path, s)


def validate(
    path: Path = cli.Argument(..., callback=input_file, help="Package to validate."),
    strict: bool = cli.Option(False, "--strict", help="Refuse every deviation from the canonical form."),
    as_json: bool = JSON_OPT,
) -> None:
    """Check container, document, every data item and every LOD; list every problem.

    Exit 0 when valid, 1 when invalid, 2 on a usage error.
    """
    from arfsec import validate_package

    with progress("validating", not as_json):
        report = validate_package(path, mode="strict" if strict else "lenient")
    if as_json:
        emit_json({"ok": report.ok, **report.to_dict()})
    else:
        for w in report.warnings:
            err.print(f"[yellow]warning:[/] {w}")
        for e in report.errors:
            err.print(f"[red]error:[/] {e}")
        status = "[green]valid[/]" if report.ok else f"[red]invalid[/] ({len(report.errors)} problems)"
        prot = (f", {report.items_protected} protected items and {report.lods_protected} LODs need keys"
                if report.items_protected else "")
        out.print(f"{path}: {status} ({report.mode}; {report.entries} entries, {report.items_checked} items, "
                  f"{report.lods_checked} LODs checked{prot}, {len(report.warnings)} warnings)")
    raise cli.Exit(0 if report.ok else 1)


def pack(
    directory: Path = cli.Argument(..., callback=input_dir, help="Directory holding arf.json and its files."),
    output: Path = cli.Option(..., "-o", "--output", callback=output_file, help="Package to write (.arf)."),
    strict: bool = cli.Option(False, "--strict", help="Validate the document strictly."),
    store: bool = cli.Option(False, "--store", help="Store every entry uncompressed, arf.json included: the "
                               "form a signed package has, so `arf sign` adds its signature in place."),
    deflate: bool = cli.Option(False, "--deflate", help="Compress arf.json (the default for an unsigned "
                                 "directory); refused when the directory holds META-INF/arfsec/ (a signature)."),
    as_json: bool = JSON_OPT,
) -> None:
    """Pack a directory into a canonical, deterministic package (written atomically).

    A directory holding META-INF/arfsec/ (an unpacked signed package) is packed with every
    entry stored, so its signature still verifies.
    """
    from arfsec import pack_directory

    signed = (directory / "META-INF" / "arfsec").is_dir()
    with progress("packing", not as_json, total=size_of(directory)):
        warnings = pack_directory(directory, output, mode="strict" if strict else "lenient", store=store,
                                  deflate=deflate)
    size = output.stat().st_size
    if as_json:
        emit_json({"ok": True, "output": str(output), "size": size, "stored": store or signed,
                   "keptSignature": signed, "warnings": [w.to_dict() for w in warnings]})
    else:
        for w in warnings:
            err.print(f"[yellow]warning:[/] {w}")
        note = " with every entry stored, keeping its signature (META-INF/arfsec/)" if signed else ""
        out.print(f"wrote {output} ({human_size(size)}){note}")


def unpack(
    path: Path = cli.Argument(..., callback=input_file, help="Package to extract."),
    output: Path = cli.Option(..., "-o", "--output", callback=output_dir, help="Directory to extract into."),
    trust: list[str] = TRUST_OPT,
    trust_files: list[Path] = TRUST_FILE_OPT,
    trust_store: Path | None = TRUST_STORE_OPT,
    as_json: bool = JSON_OPT,
) -> None:
    """Extract every entry safely: nothing is ever written outside the target directory.

    With --trust, the package is verified and each entry is written only after its bytes
    matched the signed manifest (a mismatch removes everything written)."""
    from arfsec.container import open_container, safe_extract

    policy = _trust(trust, trust_files, trust_store)
    if policy is not None:
        from arfsec.security import VerifiedPackage

        with VerifiedPackage.open(path, policy=policy) as vp, progress("extracting", not as_json):
            written = safe_extract(vp.reader, output)
    else:
        with open_container(path) as reader, progress("extracting", not as_json):
            written = safe_extract(reader, output)
    if as_json:
        emit_json({"ok": True, "output": str(output), "files": [str(p) for p in written]})
    else:
        out.print(f"extracted {len(written)} files into {output}")


def cat(
    path: str = cli.Argument(..., callback=input_file_or_url, help="Package: a path or an http(s) URL."),
    entry: str = cli.Argument(..., help="Entry name, e.g. arf.json or meshes/body.glb."),
    trust: list[str] = TRUST_OPT,
    trust_files: list[Path] = TRUST_FILE_OPT,
    trust_store: Path | None = TRUST_STORE_OPT,
    as_json: bool = cli.Option(False, "--json", help="One JSON object: size, sha256 and the bytes (as text "
                                 "when they are UTF-8, else base64)."),
) -> None:
    """Write one entry's bytes to stdout, reading nothing else of the package.

    With --trust, the signature is verified first (central directory, arf.json, envelope) and
    the entry is written only once its bytes matched the signed manifest."""
    from arfsec.container import open_container

    with _source(path) as source:
        policy = _trust(trust, trust_files, trust_store)
        if policy is not None:
            from arfsec.security import VerifiedPackage

            opened: Any = VerifiedPackage.open(source, policy=policy)
            reader = opened.reader
        else:
            opened = reader = open_container(source)
        with opened, reader.open(entry) as f:
            if as_json:
                _emit_entry(path, entry, f.read())
                return
            stdout = sys.stdout.buffer
            while chunk := f.read(1 << 20):
                stdout.write(chunk)
            stdout.flush()


def _emit_entry(path: str, entry: str, data: bytes) -> None:
    import base64
    import hashlib

    row: dict[str, Any] = {"ok": True, "path": path, "entry": entry, "size": len(data),
                           "sha256": hashlib.sha256(data).hexdigest()}
    try:
        row["text"] = data.decode("utf-8")
    except UnicodeDecodeError:
        row["base64"] = base64.b64encode(data).decode("ascii")
    emit_json(row)


def recover(
    path: Path = cli.Argument(..., callback=input_file,
                                help="Package whose in-place write (signing) was interrupted."),
    as_json: bool = JSON_OPT,
) -> None:
    """Undo an interrupted in-place signing from its rollback journal.

    Restores the last complete state of the package from the journal left next to it (a no-op
    when there is none)."""
    from arfsec.container import recover as recover_package

    result = recover_package(path)
    if as_json:
        emit_json({"ok": True, **result.to_dict()})
    elif result.action == "rolled_back":
        out.print(f"{path}: restored the last complete state ({result.restored_bytes} bytes of its tail)")
    elif result.action == "discarded":
        out.print(f"{path}: the write had not begun; removed its incomplete journal")
    else:
        out.print(f"{path}: nothing to recover")


def schema(as_json: bool = cli.Option(False, "--json", help="Wrap the schema: {\"ok\": true, \"schema\": ...}.")
           ) -> None:
    """Print the JSON Schema of the canonical ARF document (it is JSON already; --json wraps it)."""
    from arfsec import document_schema

    schema = document_schema()
    emit_json({"ok": True, "schema": schema} if as_json else schema, camel=as_json)


def register(app: cli.App) -> None:
    for fn in (inspect, validate, pack, unpack, cat, recover, schema):
        app.command()(fn)
