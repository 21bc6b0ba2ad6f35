"""Exchange commands: `arf import` (glTF/GLB/VRM -> ARF), `arf export` (ARF -> GLB) and
`arf scene export|import` (an avatar placed in a glTF scene with `MPEG_node_avatar`)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from arfsec.cli import _typed as cli
from arfsec.cli._output import emit_json, err, human_size, out, progress, size_of
from arfsec.cli._paths import input_file, output_file
from arfsec.errors import UsageError

if TYPE_CHECKING:
    from arfsec import Avatar

JSON_OPT = cli.Option(False, "--json", help="Machine-readable output on stdout.")
ASSET_OPT = cli.Option(None, "--asset", help="Asset id or name (default: the main asset).")
LOD_OPT = cli.Option(None, "--lod", help="LOD name or position (default: the first).")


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
    """Convert a glTF/GLB/VRM model into an ARF package.

    Nodes, skins, meshes, morph targets, VRM meta and licence, and animations as stored tracks.
    Deterministic: same file, same bytes."""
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
    asset: str | None = ASSET_OPT,
    lod: str | None = LOD_OPT,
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
    """Export one asset/LOD as a glTF 2.0 binary, or (--profile libarf) as a package libarf reads.

    The glTF carries the skin, morph targets and the stored tracks as animations."""
    from arfsec.exchange import export_file

    if profile not in ("gltf", "libarf"):
        raise UsageError(f"--profile must be gltf or libarf, not {profile!r}")
    if profile == "libarf":
        _export_libarf(package, output, _pick(asset), _pick(lod), track, as_json)
        return
    if track is not None:
        raise UsageError("--track goes with --profile libarf")

    with progress("exporting", not as_json):
        result = export_file(package, output, asset=_pick(asset), lod=_pick(lod))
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


scene_app = cli.App(name="scene", help="Place an avatar in a glTF scene (MPEG_node_avatar) and find it again.",
                    no_args_is_help=True)


@scene_app.command("export")
def scene_export(
    package: Path = cli.Argument(..., callback=input_file, help="ARF package to place."),
    output: Path = cli.Option(..., "-o", "--output", callback=output_file, help="Scene to write: .glb, or .gltf "
                                "(its buffer goes to NAME.bin beside it). In the package's directory or above."),
    asset: str | None = ASSET_OPT,
    lod: str | None = LOD_OPT,
    as_json: bool = JSON_OPT,
) -> None:
    """Write a glTF scene whose avatar node carries MPEG_node_avatar: the LOD's meshes, skin and
    tracks, the skeleton's avatar paths, and a reference (path, size, SHA-256) to the package."""
    from arfsec import export_scene

    with progress("exporting the scene", not as_json, total=size_of(package)):
        result = export_scene(package, output, asset=_pick(asset), lod=_pick(lod))
    if as_json:
        emit_json({"ok": True, "input": str(package), **result.summary()})
        return
    for w in result.warnings:
        err.print(f"[yellow]warning:[/] {w}")
    out.print(f"wrote {output} ({human_size(result.size)}): avatar node {result.node}, {len(result.mappings)} "
              f"avatar paths, {len(result.streams)} streams referenced")


@scene_app.command("import")
def scene_import(
    scene: Path = cli.Argument(..., callback=input_file, help="glTF scene (.gltf or .glb)."),
    node: int | None = cli.Option(None, "--node", min=0, help="The avatar node, when the scene places several."),
    trust: list[str] = cli.Option([], "--trust", help="Load the package only after verifying it against this "
                                   "key (a keystore name, a path holding a '/', or a URI). Repeatable."),
    trust_files: list[Path] = cli.Option([], "--trust-file", help="Trusted public key file. Repeatable."),
    as_json: bool = JSON_OPT,
) -> None:
    """Find the avatar a scene places (MPEG_node_avatar), check that the package it references
    is the same file (size and SHA-256), and load it; with --trust, through verification."""
    from arfsec import load_scene

    loader: Callable[..., Avatar] | None = None
    if trust or trust_files:
        from arfsec import Avatar, open_verified
        from arfsec.cli.security_cmds import _trust_policy

        policy = _trust_policy(trust, None, 1, trust_files)

        def verified_load(target: Path, **kw: Any) -> Avatar:
            with open_verified(target, policy=policy) as pkg:
                return Avatar.load(pkg, **kw)

        loader = verified_load
    with progress("loading the scene's avatar", not as_json):
        found = load_scene(scene, node=node, load=loader)
    if as_json:
        emit_json({"ok": True, "scene": str(scene), "verified": found.avatar.verified, **found.summary()})
        return
    sel = found.avatar.selection
    out.print(f"{scene}: avatar node {found.node} ({found.node_name or 'unnamed'}) places {found.package}")
    streams = ", ".join(str(s.get("name", "?")) for s in found.streams) or "none"
    verified = " (verified)" if found.avatar.verified else ""
    out.print(f"  asset {sel.asset.name}, LOD {sel.lod.name}: {len(found.avatar.meshes)} meshes, "
              f"{len(found.mappings)} avatar paths, streams: {streams}{verified}")


def _pick(value: str | None) -> str | int | None:
    return int(value) if value is not None and value.isdigit() else value


def register(app: cli.App) -> None:
    app.command("import")(import_)
    app.command("export")(export)
    app.add_typer(scene_app, name="scene")
