"""`arf convert`: move a package between the zip and ISOBMFF containers, losslessly."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from arfsec.cli import _typed as cli
from arfsec.cli._output import emit_json, human_size, out
from arfsec.cli._paths import input_file, output_file


def convert(
    package: Path = cli.Argument(..., callback=input_file,
                                   help="Package to convert (.arf zip or .mp4 ISOBMFF; found by magic)."),
    output: Path = cli.Option(..., "-o", "--output", callback=output_file,
                                 help="File to write (replaced atomically)."),
    to: str = cli.Option("", "--to", help="Target container: isobmff or zip (default: the other one)."),
    fragmented: bool = cli.Option(False, "--fragmented", help="ISOBMFF output: the animation tracks' samples in "
                                  "movie fragments (moof/traf), as a recording has them."),
    as_json: bool = cli.Option(False, "--json", help="Machine-readable output on stdout."),
) -> None:
    """Rewrite a package in the other container: the ARF document and every item byte for byte."""
    from arfsec import Package, UsageError, convert_package

    if to not in ("", "isobmff", "zip"):
        raise UsageError(f"--to must be isobmff or zip, not {to!r}")
    # The document must be ARF before it is copied: a converter is not a way around validation.
    with Package.open(package):
        pass
    target: Literal["isobmff", "zip"] | None = "isobmff" if to == "isobmff" else "zip" if to else None
    if fragmented and target is None:
        with package.open("rb") as f:
            target = "zip" if f.read(8)[4:] == b"ftyp" else "isobmff"
    if fragmented and target == "zip":
        raise UsageError("--fragmented describes the ISOBMFF output; this conversion writes a zip")
    result = convert_package(package, output, to=target, fragmented=fragmented)
    if as_json:
        emit_json({"ok": True, "source": result.source, "target": result.target, "output": result.output,
                   "items": result.items, "itemBytes": result.item_bytes, "size": result.size})
    else:
        out.print(f"wrote {output} ({result.target}, {human_size(result.size)}): {result.items} items "
                  f"from the {result.source} package")


def register(app: cli.App) -> None:
    app.command()(convert)
