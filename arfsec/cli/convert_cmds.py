"""`arf convert`: move a package between the zip and ISOBMFF containers, losslessly; `arf
record`: record a live AAU stream into the ISOBMFF form as it arrives."""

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


def record(
    package: Path = cli.Argument(..., callback=input_file, help="Base package (zip or ISOBMFF): its items and "
                                 "tracks head the recording."),
    output: Path = cli.Option(..., "-o", "--output", callback=output_file,
                                 help="Recording to write (.mp4; must not exist)."),
    name: str = cli.Option(..., "--name", help="Track name: the entry animations/NAME.aau."),
    source: Path = cli.Option(Path("-"), "--input", callback=input_file,
                              help="AAU bytes to record: a file or a FIFO, '-' for stdin."),
    flush_every: int = cli.Option(60, "--flush-every", help="Samples per movie fragment (each fragment is "
                                  "written and fsynced as it fills)."),
    as_json: bool = cli.Option(False, "--json", help="Machine-readable output on stdout."),
) -> None:
    """Record a live AAU stream (CONFIG, then samples) into the ISOBMFF form, fragment by fragment.

    Ctrl-C stops the recording: the whole units received so far are kept.
    """
    import sys
    import time

    from arfsec import TrackRecorder, UsageError
    from arfsec.cli._output import progress
    from arfsec.tracks import check_track_name

    check_track_name(name)  # the rule of `arf tracks add`
    if output.exists():
        raise UsageError(f"{output} exists; a recording is never written over another file", field="output")
    stream = sys.stdin.buffer if str(source) == "-" else open(source, "rb")  # noqa: SIM115 (closed below)
    started, received, stopped = time.perf_counter(), 0, False
    try:
        with TrackRecorder(package, output, name, flush_every=flush_every) as rec, \
                progress("recording", not as_json) as step:
            read = getattr(stream, "read1", stream.read)  # what has arrived, not a full 64 KiB
            try:
                while chunk := read(1 << 16):
                    received += len(chunk)
                    rec.feed(chunk)
                    rate = received / max(time.perf_counter() - started, 1e-9)
                    step(f"{rec.samples} samples, {human_size(received)} at {human_size(int(rate))}/s")
            except KeyboardInterrupt:  # the way a live recording is stopped: keep what arrived
                stopped = True
            result = rec.close(drop_partial=stopped)
    finally:
        if stream is not sys.stdin.buffer:
            stream.close()
    seconds = time.perf_counter() - started
    if as_json:
        emit_json({"ok": True, "output": result.output, "entry": result.entry, "samples": result.samples,
                   "fragments": result.fragments, "size": result.bytes, "received": received,
                   "seconds": round(seconds, 3), "stopped": stopped, "droppedSignature": result.dropped_signature})
        return
    out.print(f"recorded {result.samples} samples into {result.output} as {result.entry} ({result.fragments} "
              f"fragments, {human_size(received)} received in {seconds:.2f} s, "
              f"{human_size(int(received / seconds)) if seconds else '-'}/s)")
    if result.dropped_signature:
        out.print("note: the base package's signature was dropped (it does not cover the recording): sign the "
                  "recording when it is complete")


def register(app: cli.App) -> None:
    app.command()(convert)
    app.command()(record)
