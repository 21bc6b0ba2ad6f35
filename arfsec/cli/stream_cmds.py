"""Stream commands: `arf stream encode|dump|validate` and `arf tracks list|add|import|extract`.

`stream` works on bare `.aau` files (ARF.md section 7); `tracks` on the tracks stored in a
package (section 4). The JSON of `encode` and `dump --json` is the `decoded` shape of
`../shared/vectors/vectors.json` (one object per AAU), so `dump --json | encode` gives the same
bytes back. The library does the work (`arfsec.stream`, `arfsec.tracks`), imported inside each
command so `arf --help` does not load numpy.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from arfsec.cli import _typed as cli
from arfsec.cli._output import emit_json, err, human_size, out, progress, size_of
from arfsec.cli._paths import input_file, output_file

JSON_OPT = cli.Option(False, "--json", help="Machine-readable output on stdout.")
STREAM_IN = cli.Argument(..., callback=input_file, help="AAU stream file (.aau, or libarf's .bin).")
PACKAGE_IN = cli.Argument(..., callback=input_file, help="Avatar package (.arf).")

stream_app = cli.App(name="stream", help="Encode, dump and validate AAU animation streams.",
                         no_args_is_help=True)
tracks_app = cli.App(name="tracks", help="List, add and extract the animation tracks stored in a package.",
                         no_args_is_help=True)


# --- stream -----------------------------------------------------------------------------------
@stream_app.command("encode")
def encode(
    source: Path = cli.Argument(..., callback=input_file,
                                  help="JSON array of units, as `arf stream dump --json` prints; - for stdin."),
    output: Path = cli.Option(..., "-o", "--output", callback=output_file, help="Stream to write (.aau)."),
    as_json: bool = JSON_OPT,
) -> None:
    """Encode JSON units into an AAU stream; refuses what the decoder would refuse (CONFIG first, ...).

    Input: a JSON array, one object per AAU, e.g. [{"type": "CONFIG", "timestamp": 0, "profile":
    "urn:arfsec:framework:arkit:blendshapes:52", "timescale": 30.0}, {"type": "BLENDSHAPE",
    "timestamp": 0, "set": 0, "entries": [{"index": 43, "weight": 0.5}]}]. Every type and member:
    docs/formats.md.
    """
    from arfsec import atomic_write, parse_strict_json
    from arfsec.errors import MalformedError
    from arfsec.stream import decode_stream, encode_stream, units_from_json

    raw = sys.stdin.buffer.read() if str(source) == "-" else _read_file(source)
    try:
        units = units_from_json(parse_strict_json(raw))
    except ValueError as e:
        raise MalformedError(f"{source}: {e}") from None
    data = encode_stream(units)
    result = decode_stream(data, keep_unknown=True)  # nothing is written that we would refuse to read
    with atomic_write(output, mode=0o644) as f:
        f.write(data)
    if as_json:
        emit_json({"ok": True, "output": str(output), "units": len(units), "size": len(data),
                   "skipped": len(result.skipped)})
    else:
        out.print(f"wrote {output}: {len(units)} units, {human_size(len(data))}")


@stream_app.command("dump")
def dump(
    source: Path = STREAM_IN,
    limit: int = cli.Option(200, "--limit", min=1, help="Rows shown in the table (--json prints every unit)."),
    as_json: bool = cli.Option(False, "--json", help="A JSON array, one object per AAU (vectors.json shape)."),
) -> None:
    """Show every unit of a stream: a table, or with --json the input `arf stream encode` takes."""
    from arfsec.stream import decode_stream, unit_offsets, units_to_json

    data = _read_file(source)
    result = decode_stream(data, keep_unknown=True)
    if as_json:
        emit_json(units_to_json(result.units), camel=False)  # the input `encode` takes
        return
    timescale = result.config.timescale if result.config else None
    from rich.table import Table

    table = Table("#", "offset", "type", "timestamp", "time s", "set", "n", "entries", title=str(source))
    for k, (offset, unit) in enumerate(zip(unit_offsets(data), result.units, strict=True)):
        if k >= limit:
            break
        table.add_row(*_row(k, offset, unit, timescale))
    out.print(table)
    if len(result.units) > limit:
        out.print(f"... {len(result.units) - limit} more units (--limit, or --json for all)")
    for w in result.warnings:
        err.print(f"[yellow]warning:[/] {w.message} at byte offset {w.offset} (unit {w.unit})")


@stream_app.command("validate")
def validate(
    source: Path = STREAM_IN,
    avatar: Path | None = cli.Option(None, "--avatar", callback=input_file,
                                       help="Package whose sets the stream must address (all assets and LODs)."),
    lenient: bool = cli.Option(False, "--lenient", help="Report unknown sets and out-of-range indices as "
                                 "warnings (libarf drops them) instead of errors."),
    as_json: bool = JSON_OPT,
) -> None:
    """Decode the whole stream and check it; exit 0 when valid, 1 when invalid, 2 on a usage error."""
    from arfsec.tracks import check_stream, peek_profile, stream_constraints

    with progress("validating", not as_json):
        data = _read_file(source)
        constraints = None
        if avatar is not None:
            constraints = stream_constraints(avatar, profile=peek_profile(data), strict=not lenient)
        check = check_stream(data, constraints)
    report = {"ok": check.ok, "path": str(source), "avatar": str(avatar) if avatar else None,
              "sets": len(constraints.sets) if constraints else None, **check.to_dict()}
    if as_json:
        emit_json(report)
    else:
        _render_check(source, check)
    raise cli.Exit(0 if check.ok else 1)


# --- tracks -----------------------------------------------------------------------------------
@tracks_app.command("list")
def list_cmd(package: Path = PACKAGE_IN, as_json: bool = JSON_OPT) -> None:
    """List stored tracks and their named sequences (reads only arf.json and index.json)."""
    from arfsec.tracks import list_tracks

    listing = list_tracks(package)
    if as_json:
        emit_json({"ok": True, "path": str(package), "tracks": [t.to_dict() for t in listing.tracks],
                   "unattached_sequences": [s.to_json() for s in listing.unattached]})
        return
    from rich.table import Table

    table = Table("name", "entry", "size", "declared", "sequences", title=str(package))
    for t in listing.tracks:
        seqs = ", ".join(f"{s.name} [{s.start}, {s.end}]" for s in t.sequences)
        declared = ("yes" if t.declared else "no (libarf)") + (", protected" if t.protected else "")
        table.add_row(t.name, t.uri, human_size(t.size), declared, seqs)
    out.print(table if listing.tracks else f"{package}: no animation tracks")
    for s in listing.unattached:
        err.print(f"[yellow]warning:[/] sequence {s.name!r} names {s.uri}, which is not a track of the package")


@tracks_app.command("add")
def add(
    package: Path = PACKAGE_IN,
    name: str = cli.Argument(..., help="Track name: stored as animations/NAME.aau."),
    stream: Path = STREAM_IN,
    sequence: list[str] = cli.Option([], "--sequence", "-s", help="Named range NAME:START:END in ticks "
                                       "(inclusive); repeat for several."),
    output: Path | None = cli.Option(None, "-o", "--output", callback=output_file,
                                       help="Write here instead of rewriting PACKAGE."),
    replace: bool = cli.Option(False, "--replace", help="Overwrite an existing track of that name."),
    declare_profile: bool = cli.Option(True, "--declare-profile/--no-declare-profile",
                                         help="List the stream's profile URN in preamble.supportedAnimations."),
    as_json: bool = JSON_OPT,
) -> None:
    """Validate a stream against the package, then store it as given (atomic rewrite).

    The document changes, so an existing signature no longer verifies: META-INF/arfsec/ is dropped.
    """
    from arfsec.tracks import add_track, parse_sequence_spec

    with progress("adding track", not as_json):
        seqs = [parse_sequence_spec(s) for s in sequence]
        result = add_track(package, name, _read_file(stream), sequences=seqs, replace=replace, output=output,
                           declare_profile=declare_profile)
    if as_json:
        emit_json({"ok": True, **result.to_dict()})
        return
    c = result.check
    verb = "replaced" if result.replaced else "added"
    out.print(f"{verb} track {result.name} ({result.uri}, data item {result.data_id}): {c.units} units, "
              f"{human_size(c.size)}, profile {c.config.profile if c.config else None} -> {result.output}")
    for s in result.sequences:
        out.print(f"  sequence {s.name} [{s.start}, {s.end}]")
    for note in result.notes:
        err.print(f"[yellow]note:[/] {note}")


@tracks_app.command("import")
def import_(
    animation: Path = cli.Argument(..., callback=input_file, help="VRM Animation file (.vrma)."),
    avatar: Path = cli.Option(..., "--avatar", callback=input_file,
                                help="VRM-based avatar package (.arf) to add the track to."),
    name: str | None = cli.Option(None, "--name", help="Track name (default: the file's stem)."),
    rate: float = cli.Option(30.0, "--rate", help="Sample at this many frames per second and at every key; "
                               "0: at the key times only."),
    replace: bool = cli.Option(False, "--replace", help="Overwrite an existing track of that name."),
    as_json: bool = JSON_OPT,
) -> None:
    """Retarget a VRM Animation onto the avatar through its humanoid map and store it as a track.

    Bones move in world space as in the animation, whatever the two rest poses are; bones the
    avatar lacks, expressions and look-at are reported, not converted.
    """
    from arfsec.exchange import import_vrma

    if not (rate >= 0 and rate < float("inf")):
        from arfsec.errors import UsageError

        raise UsageError("--rate must be a number of frames per second (0: key times only)")
    with progress("importing animation", not as_json, total=size_of(animation)):
        result = import_vrma(animation, avatar, name=name, rate=rate or None, replace=replace)
    if as_json:
        emit_json({"ok": True, "input": str(animation), "package": str(avatar), **result.to_dict()})
        return
    for w in result.warnings:
        err.print(f"[yellow]warning:[/] {w}")
    out.print(f"added track {result.name} to {avatar}: {result.frames} frames at {result.timescale:g} Hz, "
              f"{len(result.bones)} bones ({', '.join(result.bones)})")


@tracks_app.command("extract")
def extract(
    package: Path = PACKAGE_IN,
    name: str = cli.Argument(..., help="Track name (as `arf tracks list` shows), item name or entry."),
    output: Path = cli.Option(..., "-o", "--output", callback=output_file, help="Stream file to write (.aau)."),
    as_json: bool = JSON_OPT,
) -> None:
    """Write one track's stored bytes, reading nothing else of the package but arf.json."""
    from arfsec import atomic_write
    from arfsec.tracks import extract_track

    data = extract_track(package, name)
    with atomic_write(output, mode=0o644) as f:
        f.write(data)
    if as_json:
        emit_json({"ok": True, "output": str(output), "size": len(data)})
    else:
        out.print(f"wrote {output} ({human_size(len(data))})")


# --- helpers ----------------------------------------------------------------------------------
def _read_file(path: Path) -> bytes:
    from arfsec.errors import UsageError

    try:
        return path.read_bytes()
    except OSError as e:
        raise UsageError(f"cannot read {path}: {e.strerror}") from None


def _row(k: int, offset: int, unit: Any, timescale: float | None) -> list[str]:
    from arfsec.stream import ConfigUnit, UnknownUnit

    if isinstance(unit, ConfigUnit):
        return [str(k), str(offset), "CONFIG", str(unit.timestamp), "", "", "",
                f"profile {unit.profile}, {unit.timescale:g} ticks/s"]
    if isinstance(unit, UnknownUnit):
        return [str(k), str(offset), f"type {unit.type_code}", "", "", "", "", f"skipped, {unit.length} bytes"]
    time = f"{unit.timestamp / timescale:.3f}" if timescale else ""
    return [str(k), str(offset), unit.kind.upper(), str(unit.timestamp), time, str(unit.set_id), str(unit.count),
            _entries(unit)]


def _entries(unit: Any, shown: int = 4) -> str:
    """A short view of the first entries: index=value for weights, indices otherwise."""
    idx = unit.indices.tolist()[:shown]
    weights = getattr(unit, "weights", None)
    if weights is not None:
        text = " ".join(f"{i}={w:.3g}" for i, w in zip(idx, weights.tolist(), strict=False))
    elif hasattr(unit, "coords"):
        text = " ".join(f"{i}=({', '.join(f'{c:.3g}' for c in xyz)})"
                        for i, xyz in zip(idx, unit.coords.tolist(), strict=False))
    else:
        text = "joints " + " ".join(str(i) for i in idx)
    return text + (" …" if unit.count > shown else "")


def _render_check(source: Path, check: Any) -> None:
    for w in check.warnings:
        err.print(f"[yellow]warning:[/] {w.message} at byte offset {w.offset} (unit {w.unit})")
    if check.error is not None:
        err.print(f"[red]error:[/] {check.error.message}")
        out.print(f"{source}: [red]invalid[/]")
        return
    kinds = ", ".join(f"{n} {k}" for k, n in check.samples.items() if n) or "no samples"
    config = f"profile {check.config.profile}, {check.config.timescale:g} ticks/s" if check.config else "no CONFIG"
    duration = f", {check.duration:.2f} s" if check.duration is not None else ""
    out.print(f"{source}: [green]valid[/] ({check.units} units: {kinds}{duration}; {config})")


def register(app: cli.App) -> None:
    app.add_typer(stream_app, name="stream")
    app.add_typer(tracks_app, name="tracks")
