"""`arf sample`: generate a realistic, valid avatar package."""

from __future__ import annotations

from pathlib import Path

from arfsec.cli import _typed as cli
from arfsec.cli._output import emit_json, human_size, out, progress
from arfsec.cli._paths import output_file


def sample(
    output: Path = cli.Option(..., "-o", "--output", callback=output_file, help="Package to write (.arf)."),
    vertices: int = cli.Option(30_000, "--vertices", min=200, max=5_000_000, help="Body vertices (about)."),
    joints: int = cli.Option(65, "--joints", min=2, max=1000, help="Skeleton joints."),
    blendshapes: int = cli.Option(52, "--blendshapes", min=1, max=52, help="ARKit blendshapes (first K)."),
    seed: int = cli.Option(0, "--seed", help="Random seed; the same options give the same bytes."),
    with_animation: bool = cli.Option(False, "--with-animation",
                                        help="Store a smile (face) and a wave and a dance (body) track."),
    as_json: bool = cli.Option(False, "--json", help="Machine-readable output on stdout."),
) -> None:
    """Write a sample humanoid: skinned body, 52 ARKit blendshapes, landmarks, textures, 2 LODs."""
    from arfsec import SampleOptions, generate_sample

    opts = SampleOptions(vertices=vertices, joints=joints, blendshapes=blendshapes, seed=seed,
                         animation=with_animation)
    with progress("sample", not as_json) as step:
        doc = generate_sample(output, opts, progress=step)
    size = output.stat().st_size
    info = {"output": str(output), "size": size, "avatar_id": doc.metadata.id,
            "joints": len(doc.components.skeletons[0].joints) if doc.components.skeletons else 0,
            "blendshapes": sum(len(b.shapes) for b in doc.components.blendshapeSets or []),
            "data_items": len(doc.data)}
    if as_json:
        emit_json({"ok": True, **info})
    else:
        out.print(f"wrote {output} ({human_size(size)}): {info['joints']} joints, "
                  f"{info['blendshapes']} blendshapes, {info['data_items']} data items")


def register(app: cli.App) -> None:
    app.command()(sample)
