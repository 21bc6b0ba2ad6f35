"""Security commands: `keys generate|list|export`, `sign`, `verify`, `auth-features set|check`.

Passphrases come from `--passphrase-file`, `$ARFSEC_PASSPHRASE` or a prompt, never from an
argument. `arf verify` exits 0 when verified and trusted, 3 when valid but untrusted, 4 when
invalid, 1 when malformed, 2 on a usage error; `auth-features check` exits 0 on a match and
3 on no match, with the same codes otherwise.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from arfsec.cli import _typed as cli
from arfsec.cli._output import emit_json, err, out, progress, size_of
from arfsec.cli._paths import input_dir, input_file, output_file
from arfsec.errors import KeyExists, TamperedPackage, UsageError
from arfsec.limits import DEFAULT_LIMITS

if TYPE_CHECKING:
    import numpy as np
    import numpy.typing as npt

    from arfsec.security import PrivateKey, PublicKey, TrustPolicy

JSON_OPT = cli.Option(False, "--json", help="Machine-readable output on stdout.")
PASSPHRASE_OPT = cli.Option(
    None, "--passphrase-file", callback=input_file,
    help="Read the key passphrase from this file (else $ARFSEC_PASSPHRASE, else a prompt)."
)
_MAX_NPY = DEFAULT_LIMITS.max_feature_file
TRUST_OPT = cli.Option([], "--trust", help="Trusted public key: a keystore name, a path holding a '/' "
                         "(./alice.pem), or a did:key:/file:/https: URI (pinned). A bare name is never read as a "
                         "file. Repeatable.")
TRUST_FILE_OPT = cli.Option([], "--trust-file", help="Trusted public key file (PEM/JWK). Repeatable.")

keys_app = cli.App(help="Manage signing (ed25519, p256) and encryption (x25519) keys.", no_args_is_help=True)
auth_app = cli.App(help="Encrypted face/voice features and the user association check.", no_args_is_help=True)


# --- helpers -------------------------------------------------------------------------------


def _say(message: str) -> None:
    # emoji=False: "did:key:z6..." must not turn into a key emoji.
    out.print(message, emoji=False)


def _warn(message: str) -> None:
    err.print(message, emoji=False)


def _private_key(name: str, passphrase_file: Path | None) -> PrivateKey:
    from arfsec.cli._secrets import unlock
    from arfsec.security import Keystore

    store = Keystore()
    store.info(name)  # KeyNotFound before asking for a passphrase
    return unlock(f"key {name!r}", passphrase_file, lambda secret: store.private_key(name, secret))


def _public_key_arg(value: str) -> tuple[PublicKey, str | None]:
    """A key given as a URI (resolved and pinned), a path (it holds a `/`), or a keystore
    name: names are never looked up as files (`arfsec.security.keyref`)."""
    from arfsec.security import public_key_ref

    return public_key_ref(value)


def _trust_policy(trust: list[str], trust_store: Path | None, threshold: int,
                  trust_files: list[Path] | None = None) -> TrustPolicy:
    from arfsec.security import TrustPolicy, arfsec_home, public_key_file

    keys = [_public_key_arg(t)[0] for t in trust] + [public_key_file(p) for p in trust_files or []]
    try:
        if trust_store is not None:
            return TrustPolicy.from_directory(trust_store, threshold=threshold, extra=keys)
        default = arfsec_home() / "trust"
        if not keys and default.is_dir():
            return TrustPolicy.from_directory(default, threshold=threshold)
        return TrustPolicy(keys, threshold)
    except ValueError as e:
        raise UsageError(str(e)) from None


def _load_vector(path: Path, what: str) -> npt.NDArray[np.float32]:
    import numpy as np

    try:
        if path.stat().st_size > _MAX_NPY:
            raise UsageError(f"{path} is larger than {_MAX_NPY} bytes: not a feature vector")
        arr = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as e:  # an empty file is EOFError
        raise UsageError(f"cannot read {what} vector {path}: {e}") from None
    if not isinstance(arr, np.ndarray) or arr.ndim != 1:
        raise UsageError(f"{path} must hold a 1-D array (a .npy file), not {getattr(arr, 'shape', '?')}")
    return arr.astype(np.float32)


# --- keys ----------------------------------------------------------------------------------


@keys_app.command("generate")
def keys_generate(
    name: str = cli.Argument(..., help="Name of the new key."),
    key_type: str = cli.Option("ed25519", "--type", help="ed25519 (signing, default), p256 (signing) or x25519 "
                                 "(receiving encrypted features)."),
    passphrase_file: Path | None = PASSPHRASE_OPT,
    as_json: bool = JSON_OPT,
) -> None:
    """Create a key in the keystore ($ARFSEC_HOME/keys), encrypted under a passphrase (8+ characters)."""
    from arfsec.cli._secrets import new_passphrase
    from arfsec.security import Keystore

    if key_type not in ("ed25519", "p256", "x25519"):
        raise UsageError(f"--type must be ed25519, p256 or x25519, not {key_type!r}")
    store = Keystore()
    if store.exists(name):  # before asking for a passphrase
        raise KeyExists(f"a key named {name!r} already exists in {store.directory}")
    info = store.generate(name, key_type, passphrase=new_passphrase(f"key {name!r}", passphrase_file))
    path = store.directory / f"{info.name}.key.json"
    export = f"arf keys export {info.name} > {info.name}.pub.pem"
    if as_json:
        emit_json({"ok": True, **info.to_dict(), "directory": str(store.directory), "path": str(path),
                   "export": export})
    else:
        _say(f"generated {info.type} key [bold]{info.name}[/] keyid {info.keyid}")
        _say(f"  stored in {path} (encrypted; back it up, it cannot be recovered without the passphrase)")
        _say(f"  share the public key: {export}")


@keys_app.command("import")
def keys_import(
    name: str = cli.Argument(..., help="Name for the key in the keystore."),
    key_file: Path = cli.Argument(..., callback=input_file, help="Private key: PKCS#8 PEM (ed25519, p256, x25519)."),
    pem_passphrase_file: Path | None = cli.Option(None, "--pem-passphrase-file", callback=input_file,
                                                    help="Passphrase of an encrypted PEM (else none)."),
    passphrase_file: Path | None = PASSPHRASE_OPT,
    as_json: bool = JSON_OPT,
) -> None:
    """Store an existing private key in the keystore, encrypted under a new passphrase."""
    from arfsec.cli._secrets import new_passphrase
    from arfsec.errors import KeyFormatError, LimitExceeded
    from arfsec.limits import DEFAULT_LIMITS
    from arfsec.security import Keystore, PrivateKey, passphrase_from_sources

    store = Keystore()
    if store.exists(name):
        raise KeyExists(f"a key named {name!r} already exists in {store.directory}")
    cap = DEFAULT_LIMITS.max_key_size
    with key_file.open("rb") as f:
        data = f.read(cap + 1)
    if len(data) > cap:
        raise LimitExceeded("max_key_size", len(data), cap, where=str(key_file))
    pem_secret = passphrase_from_sources(pem_passphrase_file, {}) if pem_passphrase_file else None
    try:
        key = PrivateKey.from_pem(data, pem_secret)
    except (TypeError, ValueError) as e:
        raise KeyFormatError(f"{key_file} is not a usable private key PEM ({e})") from None
    info = store.add(name, key, passphrase=new_passphrase(f"key {name!r}", passphrase_file))
    if as_json:
        emit_json({"ok": True, **info.to_dict(), "directory": str(store.directory)})
    else:
        _say(f"imported {info.type} key [bold]{info.name}[/] keyid {info.keyid} into {store.directory}")


@keys_app.command("delete")
def keys_delete(
    name: str = cli.Argument(..., help="Key to delete."),
    yes: bool = cli.Option(False, "--yes", help="Do not ask for confirmation (needed without a terminal)."),
    as_json: bool = JSON_OPT,
) -> None:
    """Delete a key from the keystore. Export its public key first if it signed packages."""
    from arfsec.security import Keystore

    store = Keystore()
    info = store.info(name)
    if not yes:
        if not sys.stdin.isatty():
            raise UsageError(f"deleting key {name!r} cannot be undone: pass --yes to confirm")
        cli.confirm(f"delete {info.type} key {name!r} ({info.keyid})? This cannot be undone", abort=True,
                      err=True)
    store.delete(name)
    if as_json:
        emit_json({"ok": True, "deleted": info.to_dict()})
    else:
        _say(f"deleted key {name} ({info.keyid})")


@keys_app.command("passwd")
def keys_passwd(
    name: str = cli.Argument(..., help="Key whose passphrase changes."),
    passphrase_file: Path | None = PASSPHRASE_OPT,
    new_passphrase_file: Path | None = cli.Option(None, "--new-passphrase-file", callback=input_file,
                                                    help="The new passphrase (else a prompt at a terminal)."),
    as_json: bool = JSON_OPT,
) -> None:
    """Re-encrypt a key under a new passphrase (atomic: the old file stays until the new one is whole)."""
    from arfsec.cli._secrets import new_passphrase, unlock
    from arfsec.security import Keystore

    store = Keystore()
    store.info(name)
    old = unlock(f"key {name!r}", passphrase_file, lambda secret: (store.private_key(name, secret), secret)[1])
    new = new_passphrase(f"the new passphrase of key {name!r}", new_passphrase_file, option="--new-passphrase-file",
                         use_env=False)
    info = store.change_passphrase(name, old, new)
    if as_json:
        emit_json({"ok": True, **info.to_dict()})
    else:
        _say(f"changed the passphrase of key {name}")


@keys_app.command("list")
def keys_list(as_json: bool = JSON_OPT) -> None:
    """List the keys in the keystore (no passphrase needed: public parts only)."""
    from arfsec.security import Keystore

    store = Keystore()
    infos = store.list()
    if as_json:
        emit_json({"ok": True, "directory": str(store.directory), "keys": [i.to_dict() for i in infos]})
        return
    if not infos:
        _say(f"no keys in {store.directory} (create one with `arf keys generate NAME`)")
    for i in infos:
        _say(f"{i.name:<24} {i.type:<8} {i.keyid}  {i.created}")


@keys_app.command("export")
def keys_export(
    name: str = cli.Argument(..., help="Key to export."),
    jwk: bool = cli.Option(False, "--jwk", help="Print a JWK instead of PEM."),
    did: bool = cli.Option(False, "--did", help="Print the did:key URI (Ed25519 and X25519)."),
    as_json: bool = JSON_OPT,
) -> None:
    """Print a public key (PEM by default) on stdout. Private keys are never exported."""
    import json

    from arfsec.security import Keystore, did_key_from_public

    key = Keystore().public_key(name)
    did_uri = did_key_from_public(key) if key.type != "p256" else None
    if did and did_uri is None:
        raise UsageError("did:key export is for ed25519 and x25519 keys")
    if as_json:
        emit_json({"ok": True, "name": name, "type": key.type, "keyid": key.keyid, "pem": key.to_pem().decode(),
                   "jwk": key.to_jwk(), "did": did_uri})
    elif jwk:
        sys.stdout.write(json.dumps(key.to_jwk(), indent=2) + "\n")
    elif did:
        sys.stdout.write(f"{did_uri}\n")
    else:
        sys.stdout.write(key.to_pem().decode())


# --- sign and verify -----------------------------------------------------------------------


def sign(
    path: Path = cli.Argument(..., callback=input_file,
                                help="Package to sign: the signature is written in place when the package is "
                                "stored and canonical (as `arf pack --store` and signing make it), else the "
                                "package is re-written atomically."),
    key: str = cli.Option(..., "--key", help="Keystore key to sign with (ed25519 or p256)."),
    name: str | None = cli.Option(None, "--name", help="Package name owner/avatar (first signature)."),
    version: str | None = cli.Option(None, "--version", help="Package version, SemVer (first signature)."),
    output: Path | None = cli.Option(None, "-o", "--output", callback=output_file,
                                       help="Write the signed package here instead."),
    replace: bool = cli.Option(False, "--replace", help="Drop existing signatures and sign afresh."),
    rewrite: bool = cli.Option(False, "--rewrite", help="Copy the whole package to a new file and rename it "
                                 "over the old one even when the signature could be written in place."),
    passphrase_file: Path | None = PASSPHRASE_OPT,
    as_json: bool = JSON_OPT,
) -> None:
    """Sign every entry of a package; signing a signed package adds a countersignature."""
    from arfsec.errors import VerificationError
    from arfsec.security import sign_package

    private = _private_key(key, passphrase_file)
    try:
        with progress("signing", not as_json, total=size_of(path)):
            result = sign_package(path, private, name=name, version=version, output=output, replace=replace,
                                  rewrite=rewrite)
    except VerificationError:
        if not as_json:
            _warn("[yellow]the existing signature does not match the package (it changed after "
                      "signing); check why, then sign afresh with --replace[/]")
        raise
    if as_json:
        emit_json({"ok": True, **result.to_dict()})
    else:
        what = "countersigned" if result.countersigned else "signed"
        m = result.manifest
        _say(f"{what} {result.path} as {m.name} {m.version} with {private.type} key {result.keyid} "
                  f"({result.signatures} signature{'s' if result.signatures != 1 else ''}, "
                  f"{len(m.entries) + 1} entries, {'in place' if result.in_place else 'by copy'})")


def verify(
    path: Path = cli.Argument(..., callback=input_file, help="Package to verify."),
    trust: list[str] = TRUST_OPT,
    trust_files: list[Path] = TRUST_FILE_OPT,
    trust_store: Path | None = cli.Option(None, "--trust-store", callback=input_dir,
                                            help="Directory of trusted public keys "
                                            "(default $ARFSEC_HOME/trust when no --trust is given)."),
    threshold: int = cli.Option(1, "--threshold", min=1, help="At least N distinct trusted keys must have signed."),
    entry: str | None = cli.Option(None, "--entry", help="Verify only this entry (partial access)."),
    complete: bool = cli.Option(False, "--complete", help="Refuse a partial package (one holding only some of "
                                  "the signed entries, as `arf pull --lod` writes)."),
    as_json: bool = JSON_OPT,
) -> None:
    """Verify container, signatures, manifest and every entry; report validity and trust apart.

    A partial package (a subset of the signed entries under the same envelope) is reported as
    valid and partial, with the entries it lacks; never as complete (`--complete` refuses it).
    Exit 0 verified and trusted, 3 valid but untrusted, 4 integrity failure (any byte of a
    signed package changed, CRC and zip structure included), 1 malformed and not signed, 2 usage.
    Trust comes from --trust, --trust-file, --trust-store, or $ARFSEC_HOME/trust (`arf trust add`).
    """
    from arfsec.errors import MalformedError
    from arfsec.security import check_package, verify_entry

    policy = _trust_policy(trust, trust_store, threshold, trust_files)
    if entry is not None:
        try:
            verified = verify_entry(path, entry, policy=policy)
        except MalformedError as e:
            if _claims_signature(path):
                raise TamperedPackage(f"{path} is signed, but its bytes changed: {e.message}",
                                      cause=e.code) from e
            raise
        if as_json:
            emit_json({"ok": True, "status": "trusted", "entry": entry, "size": len(verified.data),
                       "package": {"name": verified.manifest.name, "version": verified.manifest.version},
                       "signatures": [s.to_dict() for s in verified.signatures]})
        else:
            _say(f"{path}: entry {entry} verified and trusted ({len(verified.data)} bytes)")
        return
    with progress("verifying", not as_json, total=size_of(path)):
        result = check_package(path, policy=policy, complete=complete)
    if result.error is not None and result.error.exit_code == 7:
        raise result.error  # busy or interrupted: no verdict on the package, say what to do
    code, status = result.exit_code, result.status
    if code == 1 and _claims_signature(path):
        code, status = 4, "invalid"  # a changed byte in a signed package, wherever it landed
    named = [*trust, *map(str, trust_files)]
    if as_json:
        emit_json({"ok": bool(result), "path": str(path), **result.to_dict(), "status": status, "exitCode": code,
                   **({"trustSources": _trust_sources(named, trust_store)} if code == 3 else {})})
    else:
        _render_verify(path, result, status, named, trust_store)
    raise cli.Exit(code)


def _claims_signature(path: Path) -> bool:
    """Does the file name a signature envelope in its tail (the zip form's central directory or
    envelope header) or its head (the ISOBMFF form's `meta` box, format decision I3)?

    Read directly, not through the container reader: the container may be the broken part.
    """
    from arfsec.security import ENVELOPE_PATH

    window = 1 << 20
    try:
        with path.open("rb") as f:
            head = f.read(window)
            size = f.seek(0, 2)
            f.seek(max(0, size - window))
            tail = f.read()
    except OSError:
        return False
    return ENVELOPE_PATH.encode() in head or ENVELOPE_PATH.encode() in tail


def _trust_sources(trust: list[str], trust_store: Path | None) -> list[str]:
    from arfsec.security import arfsec_home

    sources = [f"--trust {t}" for t in trust]
    if trust_store is not None:
        sources.append(f"--trust-store {trust_store}")
    elif not trust:
        sources.append(f"the trust store {arfsec_home() / 'trust'}")
    return sources


def _render_verify(path: Path, result: Any, status: str, trust: list[str], trust_store: Path | None) -> None:
    label = {"trusted": "[green]verified and trusted[/]", "valid_untrusted": "[yellow]valid but NOT trusted[/]",
             "invalid": "[red]INVALID[/]", "malformed": "[red]MALFORMED[/]"}[status]
    _say(f"{path}: {label}")
    m = result.manifest
    if m is not None:
        _say(f"  package {m.name} {m.version}, avatar {m.avatar_id}, signed {m.created}")
    if result.valid:
        _say(f"  {result.entries_checked} entries match the signed manifest")
    if result.partial:
        shown = ", ".join(result.missing[:5]) + (f", ... ({len(result.missing)} in all)"
                                                 if len(result.missing) > 5 else "")
        _say(f"  [yellow]PARTIAL[/]: {len(result.missing)} signed entries are not in this copy: {shown}")
    for s in result.signatures:
        if not result.valid:  # a failing package is trusted by nobody, whoever signed it
            state = "signature checks out, but the package does not" if s.status == "valid" else (
                s.reason or s.status)
        else:
            state = "trusted" if s.trusted else (s.reason or s.status)
        _say(f"  signature {s.keyid} ({s.key_type or '?'}): {state}")
    for r in result.reasons:
        (_warn if not result.valid else _say)(f"  [{'red' if not result.valid else 'yellow'}]{r.code}[/]: "
                                                 f"{r.message}")
    if status == "valid_untrusted":
        _say(f"  trust comes from {', '.join(_trust_sources(trust, trust_store))}; add the signer's key with "
             "`arf trust add ./KEY.pem` (or pass --trust-file KEY.pem) once you know whose key it is")


# --- authentication features ---------------------------------------------------------------


@auth_app.command("set")
def auth_set(
    path: Path = cli.Argument(..., callback=input_file, help="Package to update (re-written atomically)."),
    face: Path | None = cli.Option(None, "--face", callback=input_file, help="Face feature vector (.npy, 1-D)."),
    voice: Path | None = cli.Option(None, "--voice", callback=input_file, help="Voice feature vector (.npy, 1-D)."),
    recipient: str = cli.Option(..., "--recipient", help="Verifier's X25519 key: keystore name, a path holding a "
                                  "'/' (PEM/JWK), or did:key:/file:/https: URI (recorded as publicKeyUri)."),
    as_json: bool = JSON_OPT,
) -> None:
    """Seal face/voice templates to the verifier's key with HPKE. Removes an existing
    signature (arf.json changes): sign the package afterwards."""
    from arfsec.security import did_key_from_public, set_auth_features

    vectors: list[Any] = []
    if face is None and voice is None:
        raise UsageError("give --face and/or --voice")
    key, uri = _public_key_arg(recipient)
    if key.type != "x25519":
        raise UsageError(f"--recipient must be an x25519 key (arf keys generate NAME --type x25519), "
                         f"not {key.type}")
    face_vec = _load_vector(face, "face") if face else None
    voice_vec = _load_vector(voice, "voice") if voice else None
    vectors = [v for v in (face_vec, voice_vec) if v is not None]
    try:
        result = set_auth_features(path, recipient=key, public_key_uri=uri or did_key_from_public(key),
                                   face=face_vec, voice=voice_vec)
    finally:
        for v in vectors:
            v.fill(0)
    if as_json:
        emit_json({"ok": True, **result.to_dict()})
        return
    _say(f"sealed {', '.join(result.fields)} in {result.path} to {key.keyid} ({result.public_key_uri})")
    for name in result.dropped:
        _warn(f"[yellow]warning:[/] {name} was sealed to the previous key and was removed")
    if result.removed_signature:
        _warn("[yellow]warning:[/] arf.json changed, so the package signature was removed: sign it again "
                  f"(arf sign {path} --key NAME --name OWNER/AVATAR --version X.Y.Z)")
    else:
        _warn("note: the features are covered only once the package is signed (arf sign ...)")


@auth_app.command("check")
def auth_check(
    path: Path = cli.Argument(..., callback=input_file, help="Package holding the sealed templates."),
    face: Path | None = cli.Option(None, "--face", callback=input_file, help="Live face feature vector (.npy)."),
    voice: Path | None = cli.Option(None, "--voice", callback=input_file,
                                      help="Live voice feature vector (.npy)."),
    key: str = cli.Option(..., "--key", help="Keystore X25519 key the templates are sealed to."),
    face_threshold: float = cli.Option(0.80, "--face-threshold", help="Cosine similarity needed (face)."),
    voice_threshold: float = cli.Option(0.75, "--voice-threshold", help="Cosine similarity needed (voice)."),
    trust: list[str] = TRUST_OPT,
    trust_files: list[Path] = TRUST_FILE_OPT,
    trust_store: Path | None = cli.Option(None, "--trust-store", callback=input_dir,
                                            help="Verify against this trust store first."),
    passphrase_file: Path | None = PASSPHRASE_OPT,
    as_json: bool = JSON_OPT,
) -> None:
    """Does the live person match the avatar's owner? Decrypts in memory only.

    Exit 0 match, 3 no match, 4 decryption or signature failure, 1 malformed, 2 usage.
    """
    from arfsec.security import check_user_association

    vectors: list[Any] = []
    if face is None and voice is None:
        raise UsageError("give --face and/or --voice")
    policy = _trust_policy(trust, trust_store, 1, trust_files) if (trust or trust_files or trust_store) else None
    face_vec = _load_vector(face, "face") if face else None
    voice_vec = _load_vector(voice, "voice") if voice else None
    vectors = [v for v in (face_vec, voice_vec) if v is not None]
    private = _private_key(key, passphrase_file)
    try:
        result = check_user_association(path, private, face=face_vec, voice=voice_vec, policy=policy,
                                        thresholds={"face": face_threshold, "voice": voice_threshold})
    finally:
        for v in vectors:
            v.fill(0)
    if as_json:
        emit_json({"ok": result.match, "signature_checked": policy is not None, **result.to_dict()})
    else:
        verdict = "[green]MATCH[/]" if result.match else "[red]NO MATCH[/]"
        _say(f"{path}: {verdict}")
        for m, score in result.scores.items():
            _say(f"  {m}: cosine {score:.4f} (threshold {result.thresholds[m]:.2f}) "
                      f"{'match' if result.matches[m] else 'no match'}")
        if policy is None:
            _warn("note: the package signature was not checked; pass --trust KEY to check it first")
    raise cli.Exit(0 if result.match else 3)


def register(app: cli.App) -> None:
    app.add_typer(keys_app, name="keys")
    app.command()(sign)
    app.command()(verify)
    app.add_typer(auth_app, name="auth-features")

