"""Exchange commands: `arf import` (glTF/GLB/VRM -> ARF) and `arf export` (ARF -> GLB)."""

from __future__ import annotations

from pathlib import Path

from arfsec.cli import _typed as cli
from arfsec.cli._output import emit_json, err, human_size, out, progress, size_of
from arfsec.cli._paths import input_file, output_file
from arfsec.errors import UsageError

JSON_OPT = cli.Option(False, "--json", help="Machine-readable output on stdout.")


def import_(
    model: Path = cli.Argument(..., callback=input_file, help="glTF 2.0 model: .gltf, .glb or .vrm."),
    output: Path = cli.Option(..., "-o", "--output", callback=output_file, help="Package to write (.arf)."),
    name: str | None = cli.Option(None, "--name", help="Avatar name (default: VRM meta, else the file name)."),
    age: float = cli.Option(-1, "--age", help="metadata.age; -1 means unknown (reported as a warning)."),
    gender: str = cli.Option("unspecified", "--gender", help="metadata.gender."),
    rate: float = cli.Option(30.0, "--rate", help="Sample animations at this many frames per second and "
                               "at every key time; 0 samples at the key times only."),
    as_json: bool = JSON_OPT,
) -> None:
    """Convert a glTF/GLB/VRM model into an ARF package: nodes, skins, meshes, morph targets,
    VRM meta and licence, animations as stored tracks. Deterministic: same file, same bytes."""
    from arfsec.exchange import ImportOptions, import_file

    if age != -1 and age < 0:
        raise UsageError("--age must be -1 (unknown) or a non-negative number")
    if model.suffix.lower() == ".vrma":
        raise UsageError(f"{model} is a VRM Animation (.vrma): it holds motion for a humanoid, not an avatar. Add it "
                         f"to a VRM-based package as a track: arf tracks import {model} --avatar PACKAGE")
    if not (rate >= 0 and rate < float("inf")):
        raise UsageError("--rate must be a number of frames per second (0: key times only)")
    options = ImportOptions(name=name, age=int(age) if float(age).is_integer() else age, gender=gender,
                            rate=rate or None)
    with progress("importing", not as_json, total=size_of(model)):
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
    package: Path = cli.Argument(..., callback=input_file, help="ARF package to export."),
    output: Path = cli.Option(..., "-o", "--output", callback=output_file, help="glTF binary to write (.glb), or "
                                "with --profile libarf a package (.arfz)."),
    asset: str | None = cli.Option(None, "--asset", help="Asset id or name (default: the main asset)."),
    lod: str | None = cli.Option(None, "--lod", help="LOD name or position (default: the first)."),
    profile: str = cli.Option("gltf", "--profile", help="gltf (a .glb), or libarf: a package libarf reads "
                                "(ARF.md section 9): one asset, one LOD, lengths in centimetres, mesh and "
                                "weight tensors, every joint in every frame. It DROPS protection (the output "
                                "is in the clear), the other assets and LODs, signatures (a signed package "
                                "becomes a new, unsigned one), texture sets, UVs/normals/materials, mappings "
                                "(face weights written mapped) and every track but one."),
    track: str | None = cli.Option(None, "--track", help="With --profile libarf: the stored track to write "
                                     "as the streams (default: the first with joint samples)."),
    as_json: bool = JSON_OPT,
) -> None:
    """Export one asset/LOD as a glTF 2.0 binary with skin, morph targets and the stored
    tracks as animations, or (--profile libarf) as a package libarf reads."""
    from arfsec.exchange import export_file

    def pick(value: str | None) -> str | int | None:
        return int(value) if value is not None and value.isdigit() else value

    if profile not in ("gltf", "libarf"):
        raise UsageError(f"--profile must be gltf or libarf, not {profile!r}")
    if profile == "libarf":
        _export_libarf(package, output, pick(asset), pick(lod), track, as_json)
        return
    if track is not None:
        raise UsageError("--track goes with --profile libarf")

    with progress("exporting", not as_json):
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

    with progress("exporting for libarf", not as_json):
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


def register(app: cli.App) -> None:
    app.command("import")(import_)
    app.command("export")(export)
