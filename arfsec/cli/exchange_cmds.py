"""Exchange commands: `arf import` (glTF/GLB/VRM -> ARF) and `arf export` (ARF -> GLB)."""

from __future__ import annotations

from pathlib import Path

import typer

from arfsec.cli._output import emit_json, err, errors_handled, human_size, out, progress

JSON_OPT = typer.Option(False, "--json", help="Machine-readable output on stdout.")


def import_(
    model: Path = typer.Argument(..., help="glTF 2.0 model: .gltf, .glb or .vrm."),
    output: Path = typer.Option(..., "-o", "--output", help="Package to write (.arf)."),
    name: str | None = typer.Option(None, "--name", help="Avatar name (default: VRM meta, else the file name)."),
    age: float = typer.Option(-1, "--age", help="metadata.age; -1 means unknown (reported as a warning)."),
    gender: str = typer.Option("unspecified", "--gender", help="metadata.gender."),
    rate: float = typer.Option(30.0, "--rate", help="Sample animations at this many frames per second and "
                               "at every key time; 0 samples at the key times only."),
    as_json: bool = JSON_OPT,
) -> None:
    """Convert a glTF/GLB/VRM model into an ARF package: nodes, skins, meshes, morph targets,
    VRM meta and licence, animations as stored tracks. Deterministic: same file, same bytes."""
    from arfsec.exchange import ImportOptions, import_file

    if not model.is_file():
        err.print(f"[bold red]error:[/] {model} does not exist")
        raise typer.Exit(2)
    if age != -1 and age < 0:
        err.print("[bold red]error:[/] --age must be -1 (unknown) or a non-negative number")
        raise typer.Exit(2)
    if model.suffix.lower() == ".vrma":
        err.print(f"[bold red]error:[/] {model} is a VRM Animation (.vrma): it holds motion for a humanoid, not an "
                  f"avatar. Add it to a VRM-based package as a track: arf tracks import {model} --avatar PACKAGE")
        raise typer.Exit(2)
    if not (rate >= 0 and rate < float("inf")):
        err.print("[bold red]error:[/] --rate must be a number of frames per second (0: key times only)")
        raise typer.Exit(2)
    options = ImportOptions(name=name, age=int(age) if float(age).is_integer() else age, gender=gender,
                            rate=rate or None)
    with errors_handled(as_json), progress("importing", not as_json):
        result = import_file(model, output, options=options)
    size = output.stat().st_size
    if as_json:
        emit_json({"ok": True, "input": str(model), "output": str(output), "size": size, **result.summary()})
        return
    for w in result.warnings:
        err.print(f"[yellow]warning:[/] {w}")
    c = result.counts
    out.print(f"wrote {output} ({human_size(size)}) from {result.source_format}: {c['meshes']} meshes, "
              f"{c['vertices']} vertices, {c['skeletons']} skeletons ({c['joints']} joints), "
              f"{c['shapes']} blendshapes, {c['tracks']} tracks")
    lic = result.document.metadata.license
    if lic is not None:
        fields = lic.model_dump(mode="json", exclude_none=True)
        out.print("license: " + ", ".join(f"{k}={v}" for k, v in fields.items()))


def export(
    package: Path = typer.Argument(..., help="ARF package to export."),
    output: Path = typer.Option(..., "-o", "--output", help="glTF binary to write (.glb), or with "
                                "--profile libarf a package (.arfz)."),
    asset: str | None = typer.Option(None, "--asset", help="Asset id or name (default: the main asset)."),
    lod: str | None = typer.Option(None, "--lod", help="LOD name or position (default: the first)."),
    profile: str = typer.Option("gltf", "--profile", help="gltf (a .glb), or libarf: a package libarf reads "
                                "(ARF.md section 9): one asset, one LOD, lengths in centimetres, mesh and "
                                "weight tensors, every joint in every frame. It DROPS protection (the output "
                                "is in the clear), the other assets and LODs, signatures (a signed package "
                                "becomes a new, unsigned one), texture sets, UVs/normals/materials, mappings "
                                "(face weights written mapped) and every track but one."),
    track: str | None = typer.Option(None, "--track", help="With --profile libarf: the stored track to write "
                                     "as the streams (default: the first with joint samples)."),
    as_json: bool = JSON_OPT,
) -> None:
    """Export one asset/LOD as a glTF 2.0 binary with skin, morph targets and the stored
    tracks as animations, or (--profile libarf) as a package libarf reads."""
    from arfsec.exchange import export_file

    if not package.is_file():
        err.print(f"[bold red]error:[/] {package} does not exist")
        raise typer.Exit(2)

    def pick(value: str | None) -> str | int | None:
        return int(value) if value is not None and value.isdigit() else value

    if profile not in ("gltf", "libarf"):
        err.print(f"[bold red]error:[/] --profile must be gltf or libarf, not {profile!r}")
        raise typer.Exit(2)
    if profile == "libarf":
        _export_libarf(package, output, pick(asset), pick(lod), track, as_json)
        return
    if track is not None:
        err.print("[bold red]error:[/] --track goes with --profile libarf")
        raise typer.Exit(2)

    with errors_handled(as_json), progress("exporting", not as_json):
        result = export_file(package, output, asset=pick(asset), lod=pick(lod))
    if as_json:
        emit_json({"ok": True, "input": str(package), "output": str(output), **result.summary()})
        return
    for w in result.warnings:
        err.print(f"[yellow]warning:[/] {w}")
    c = result.counts
    out.print(f"wrote {output} ({human_size(len(result.glb))}): {c['meshes']} meshes, {c['skins']} skins, "
              f"{c['morph_targets']} morph targets, {c['animations']} animations")


def _export_libarf(package: Path, output: Path, asset: str | int | None, lod: str | int | None,
                   track: str | None, as_json: bool) -> None:
    from arfsec import export_libarf

    with errors_handled(as_json), progress("exporting for libarf", not as_json):
        result = export_libarf(package, output, asset=asset, lod=lod, track=track)
    if as_json:
        emit_json({"ok": True, "input": str(package), **result.summary()})
        return
    for w in result.warnings:
        err.print(f"[yellow]warning:[/] {w}")
    for d in result.dropped:
        err.print(f"[yellow]dropped:[/] {d}")
    c = result.counts
    out.print(f"wrote {output} ({human_size(output.stat().st_size)}) for libarf: {c['vertices']} vertices, "
              f"{c['joints']} joints, {c['shapes']} blendshapes, {c['landmarks']} landmarks, {c['frames']} frames"
              + (f" of track {result.track!r}" if result.track else " (rest pose)"))


def register(app: typer.Typer) -> None:
    app.command("import")(import_)
    app.command("export")(export)
