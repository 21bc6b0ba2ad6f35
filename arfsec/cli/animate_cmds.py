"""`arf animate`: play an AAU stream on an avatar and write the deformed frames."""

from __future__ import annotations

import time
from pathlib import Path

import typer

from arfsec.cli._output import emit_json, err, errors_handled, out, progress


def animate(
    package: Path = typer.Argument(..., help="Avatar package."),
    stream: str = typer.Argument(..., help="An .aau file, or the name of a track stored in the package."),
    output: Path = typer.Option(..., "-o", "--output", help="Frames to write: .npz (positions) or .glb."),
    asset: str | None = typer.Option(None, "--asset", help="Asset id or name (default: the main asset)."),
    lod: str | None = typer.Option(None, "--lod", help="LOD name or position (default: the first)."),
    mesh: str | None = typer.Option(None, "--mesh", help="Mesh name (default: the first skinned mesh)."),
    sequence: str | None = typer.Option(None, "--sequence", help="Play only this named sequence of the track."),
    preview: Path | None = typer.Option(None, "--preview", help="Directory for PNG renders of chosen frames."),
    preview_frames: int = typer.Option(4, "--preview-frames", min=1, max=64, help="How many frames to render."),
    lenient: bool = typer.Option(False, "--lenient", help="Warn about out-of-range indices instead of refusing."),
    as_json: bool = typer.Option(False, "--json", help="Machine-readable summary on stdout."),
) -> None:
    """Decode the stream, deform the mesh frame by frame, write the frames and a summary."""
    from arfsec.playback import AnimateRequest, run_animation

    if output.suffix.lower() not in (".npz", ".glb"):
        err.print("[bold red]error:[/] --output must end in .npz or .glb")
        raise typer.Exit(2)
    req = AnimateRequest(package=package, stream=stream, output=output, asset=asset, lod=lod, mesh=mesh,
                         sequence=sequence, preview=preview, preview_frames=preview_frames, strict=not lenient)
    with errors_handled(as_json), progress("animating", not as_json):
        started = time.perf_counter()
        summary = run_animation(req)
        summary["wall_seconds"] = round(time.perf_counter() - started, 3)
    if as_json:
        emit_json({"ok": True, **summary})
        return
    out.print(f"{summary['frames']} frames, {summary['duration']:.2f} s of animation, "
              f"deformed at {summary['fps']:.0f} fps ({summary['vertices']} vertices) -> {output}")
    for p in summary["previews"]:
        out.print(f"preview: {p}")


def register(app: typer.Typer) -> None:
    app.command()(animate)
