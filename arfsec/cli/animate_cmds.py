"""`arf animate`: play an AAU stream on an avatar and write the deformed frames."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from arfsec.cli import _typed as cli
from arfsec.cli._output import emit_json, out, progress, size_of
from arfsec.cli._paths import input_dir, input_file, output_dir, output_file
from arfsec.errors import UsageError


def animate(
    package: Path = cli.Argument(..., callback=input_file, help="Avatar package."),
    stream: str = cli.Argument(..., help="The name of a track stored in the package, or an .aau file given by a "
                                 "path holding a '/' (./smile.aau): a bare name is never read as a file."),
    output: Path = cli.Option(..., "-o", "--output", callback=output_file,
                                help="Frames to write: .npz (positions) or .glb."),
    asset: str | None = cli.Option(None, "--asset", help="Asset id or name (default: the main asset)."),
    lod: str | None = cli.Option(None, "--lod", help="LOD name or position (default: the first)."),
    mesh: str | None = cli.Option(None, "--mesh", help="Mesh name (default: the first skinned mesh)."),
    sequence: str | None = cli.Option(None, "--sequence", help="Play only this named sequence of the track."),
    preview: Path | None = cli.Option(None, "--preview", callback=output_dir,
                                        help="Directory for PNG renders of chosen frames."),
    preview_frames: int = cli.Option(4, "--preview-frames", min=1, max=64, help="How many frames to render."),
    view: list[str] = cli.Option(["front"], "--view", help="Preview camera: front, side or three-quarter "
                                   "(repeat for several; framed to the mesh bounds)."),
    lenient: bool = cli.Option(False, "--lenient", help="Warn about out-of-range indices instead of refusing."),
    key: str | None = cli.Option(None, "--key", help="Your keystore X25519 key, to open protected items."),
    grant: Path | None = cli.Option(None, "--grant", callback=input_file, help="A grant file holding content keys."),
    passphrase_file: Path | None = cli.Option(None, "--passphrase-file", callback=input_file,
                                                help="Passphrase of --key or --grant "
                                                "(else $ARFSEC_PASSPHRASE, else a prompt)."),
    claims: Path | None = cli.Option(None, "--claims", callback=input_file,
                                       help="Requester claims (JSON: subject, roles, verified_age, licenses, "
                                            "intended_use; docs/formats.md): the policy decides first."),
    access: str = cli.Option("private", "--access", help="With --claims: public, private or gated."),
    owner: str | None = cli.Option(None, "--owner", help="With --claims: the subject owning the avatar."),
    allow: list[str] = cli.Option([], "--allow", help="With --claims: a subject on the allow list."),
    policy: Path | None = cli.Option(None, "--policy", callback=input_file,
                                       help="With --claims: a policy file (default: arfsec's)."),
    trust: list[str] = cli.Option([], "--trust", help="Animate only a package signed by this key (keystore name, "
                                    "a path holding a '/', or a key URI); every entry read is checked against the "
                                    "signed manifest. Repeatable."),
    trust_files: list[Path] = cli.Option([], "--trust-file", help="As --trust, a public key file. Repeatable."),
    trust_store: Path | None = cli.Option(None, "--trust-store", callback=input_dir,
                                            help="As --trust, every key in this directory."),
    backend: str = cli.Option("auto", "--backend", help="Skinning kernel: numpy, numba, or auto ($ARFSEC_BACKEND "
                                "if set, else numba when frames x vertices pay for loading it)."),
    as_json: bool = cli.Option(False, "--json", help="Machine-readable summary on stdout."),
) -> None:
    """Decode the stream, deform the mesh frame by frame, write the frames and a summary.

    Frames stream to the output as they are made (memory does not grow with their number);
    previews are filled, shaded renders of evenly spaced frames, named
    frame_TICK[_VIEW][_closeup].png.

    With --claims, the policy must allow `animate` (and `get-key` when the LOD is protected)
    before anything is decrypted or deformed; a refusal exits 5 with the deciding rule.
    """
    from arfsec import AnimateRequest, run_animation

    if output.suffix.lower() not in (".npz", ".glb"):
        raise UsageError(f"--output {output} must end in .npz or .glb")
    with progress("animating", not as_json, total=size_of(package)):
        from arfsec.cli.package_cmds import _trust

        trust_policy = _trust(trust, trust_files, trust_store)
        keys = key_source = None
        if trust_policy is not None and key is not None and grant is None:
            key_source = _deferred_ring(key, passphrase_file)  # unwrapped from the verified document
        elif key is not None or grant is not None:
            from arfsec.cli.protect_cmds import _keys_held

            keys, _ = _keys_held(package, key, grant, passphrase_file)
        policy_check = _policy(claims, access, owner, allow, policy) if claims is not None else None
        req = AnimateRequest(package=package, stream=stream, output=output, asset=asset, lod=lod, mesh=mesh,
                             sequence=sequence, preview=preview, preview_frames=preview_frames, strict=not lenient,
                             keys=keys, policy=policy_check, trust=trust_policy, key_source=key_source,
                             views=tuple(dict.fromkeys(view)), backend=_skin_backend(backend))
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


def _skin_backend(name: str) -> Any:
    """Checked before the package is opened; `auto` is resolved against the work in playback."""
    from arfsec import choose_skinning_backend as choose_backend

    return name if name == "auto" else choose_backend(name)


def _deferred_ring(key: str, passphrase_file: Path | None) -> Any:
    """The key ring as a function of the document, so it is built from the verified one."""
    from arfsec.cli._secrets import unlock
    from arfsec.security import KeyRing, Keystore

    store = Keystore()
    info = store.info(key)  # KeyNotFound before asking for a passphrase
    if info.type != "x25519":
        raise UsageError(f"--key {key} is a {info.type} key; wrapped content keys open with an X25519 key")
    private = unlock(f"key {key!r}", passphrase_file, lambda secret: store.private_key(key, secret))
    return lambda document: KeyRing.from_document(document, private)


def _policy(claims: Path, access: str, owner: str | None, allow: list[str], policy: Path | None) -> Any:
    from arfsec import PolicyCheck
    from arfsec.policy import load_request

    return PolicyCheck(*load_request(claims, access, owner, allow, policy))


def register(app: cli.App) -> None:
    app.command()(animate)
