"""Protection commands: `protect`, `unprotect`, `grant export|show`.

`arf protect PKG --items SELECTOR --recipient KEY...` encrypts data items (ARF.md section 5)
and wraps their content keys to each recipient's X25519 key; KEY is a keystore name or a
PEM/JWK public key file given by a path holding a `/` (a bare name is never a file). The
package signature, if any, is removed (it covered the clear bytes): sign afterwards, so the
signature covers the encrypted bytes. `arf unprotect` and `arf grant export` take the keys
you hold: your keystore X25519 key (`--key`, unwrapping the package's `wrappedKeys`) or a
grant file (`--grant`). Passphrases come from `--passphrase-file`, `$ARFSEC_PASSPHRASE` or a
prompt, never from an argument. Keys are never printed; kids (public) are.

Exit codes: 0 done, 1 malformed input, 2 usage or keystore problem, 4 a record or wrapped key
that does not decrypt, 5 no key held for a protected item (`NotLicensed`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from arfsec.cli import _typed as cli
from arfsec.cli._output import emit_json, err, out, progress, size_of
from arfsec.cli._paths import input_file, output_file
from arfsec.cli._secrets import new_passphrase, unlock
from arfsec.errors import UsageError

if TYPE_CHECKING:
    from arfsec.model import Document
    from arfsec.security import KeyRing, PublicKey

JSON_OPT = cli.Option(False, "--json", help="Machine-readable output on stdout.")
PASSPHRASE_OPT = cli.Option(
    None, "--passphrase-file", callback=input_file,
    help="Read the passphrase (of --key, or of the grant file) from this file "
         "(else $ARFSEC_PASSPHRASE, else a prompt).",
)

grant_app = cli.App(help="Grant files: the content keys you hold, encrypted at rest.", no_args_is_help=True)


def _say(message: str) -> None:
    out.print(message, emoji=False)


def _warn(message: str) -> None:
    err.print(message, emoji=False)


def _recipient(value: str) -> PublicKey:
    """A keystore name, or a PEM/JWK public key file given by a path holding a '/' (a bare
    name is never read as a file: `arfsec.security.keyref`); it must be X25519."""
    from arfsec.security import public_key_ref

    key = public_key_ref(value)[0]
    if key.type != "x25519":
        raise UsageError(f"--recipient {value} is a {key.type} key; content keys are wrapped to X25519 keys "
                         "(arf keys generate NAME --type x25519)")
    return key


def _keys_held(path: Path, key: str | None, grant: Path | None,
               passphrase_file: Path | None) -> tuple[KeyRing, Document]:
    """The content keys of `path` you hold (unwrapped with a keystore X25519 key, or from a
    grant), and the package's document."""
    from arfsec import Package
    from arfsec.security import KeyRing, Keystore, read_grant

    if (key is None) == (grant is None):
        raise UsageError("give exactly one of --key NAME (your X25519 key) or --grant FILE")
    with Package.open(path) as pkg:
        document = pkg.document
    if grant is not None:
        return unlock(f"grant {str(grant)!r}", passphrase_file, lambda secret: read_grant(grant, secret)), document
    assert key is not None
    store = Keystore()
    info = store.info(key)  # KeyNotFound before asking for a passphrase
    if info.type != "x25519":
        raise UsageError(f"--key {key} is a {info.type} key; wrapped content keys open with an X25519 key")
    private = unlock(f"key {key!r}", passphrase_file, lambda secret: store.private_key(key, secret))
    return KeyRing.from_document(document, private), document


# --- protect and unprotect -----------------------------------------------------------------


def protect(
    path: Path = cli.Argument(..., callback=input_file, help="Package to protect."),
    items: str = cli.Option(..., "--items", help="What to encrypt: data ids (12), uri globs (meshes/*.glb), "
                              "components (mesh:0, skin:0, skeleton:0, blendshapeSet:0, landmarkSet:0, "
                              "textureSet:0) or a LOD (lod:high_quality = its items no other LOD uses); "
                              "comma-separated terms are a union."),
    recipient: list[str] = cli.Option([], "--recipient", help="X25519 public key to wrap the content keys to: "
                                        "keystore name, or a PEM/JWK file by a path holding a '/'. Repeatable."),
    key_uri: str | None = cli.Option(None, "--key-uri", help="https:// licence endpoint that releases the keys "
                                       "online (recorded as keyUri)."),
    group: bool = cli.Option(False, "--group", help="One content key for all selected items (default: one each)."),
    seg_size: int = cli.Option(65536, "--segment-size", help="Plaintext bytes per encrypted record "
                                 "(4096 .. 16777216)."),
    stream_scheme: str = cli.Option("cenc", "--stream-scheme", help="AAU streams: cenc (samples stay a track, CENC "
                                      "samples in the ISOBMFF form, and animate with the keys) or records (the "
                                      "AEAD records every other item gets)."),
    output: Path | None = cli.Option(None, "-o", "--output", callback=output_file,
                                       help="Write here (default: re-write PKG in place)."),
    grant_out: Path | None = cli.Option(None, "--grant-out", callback=output_file,
                                          help="Also keep the content keys in this encrypted "
                                          "grant file (to deposit with the key service later)."),
    passphrase_file: Path | None = PASSPHRASE_OPT,
    as_json: bool = JSON_OPT,
    registry: bool = cli.Option(False, "--registry", help="Wrap the content keys to the logged-in registry's "
                                  "key-release key too, and record its endpoint as keyUri (entitled users get "
                                  "the keys with `arf pull`)."),
) -> None:
    """Encrypt data items in place of their bytes and wrap their keys to recipients."""
    from arfsec.security import protect_package, write_grant

    if not recipient and grant_out is None and not registry:
        raise UsageError("give at least one --recipient (X25519 key) or --grant-out FILE: the content keys "
                         "would otherwise exist nowhere and nobody could ever decrypt")
    if grant_out is not None and grant_out.exists():
        raise UsageError(f"{grant_out} exists; choose another name (a grant is never overwritten)")
    keys = [_recipient(r) for r in recipient]
    if registry:
        from arfsec.client import Session, registry_recipient

        # the key comes through TUF only (decision A7); the token is never unsealed here
        with Session.open(None, lambda: b"") as session:
            release_key, release_uri = registry_recipient(session.index, session.login.url)
        keys.append(release_key)
        key_uri = key_uri or release_uri
    grant_pass = new_passphrase(f"grant {str(grant_out)!r}", passphrase_file) if grant_out else None
    with progress("protecting", not as_json, total=size_of(path)):
        result = protect_package(path, output, items, recipients=keys, key_uri=key_uri, group=group,
                                 seg_size=seg_size, stream_scheme=stream_scheme)
    try:
        if grant_out is not None:
            assert grant_pass is not None
            write_grant(grant_out, result.keys, passphrase=grant_pass, avatar_id=result.avatar_id)
    finally:
        result.keys.wipe()
    if as_json:
        emit_json({"ok": True, **result.to_dict(), "grant": str(grant_out) if grant_out else None})
        return
    kids = {i.kid for i in result.items}
    _say(f"protected {len(result.items)} item(s) of {path} into {result.path} under {len(kids)} content key(s) "
         f"({'one group key' if group else 'one key per item'}; {result.seg_size}-byte records)")
    for i in result.items:
        _say(f"  {i.id:>4} {i.uri}  kid {i.kid}  {i.size} -> {i.protected_size} bytes ({i.scheme})")
    for keyid in result.recipients:
        _say(f"  wrapped to {keyid}")
    if key_uri:
        _say(f"  keyUri {key_uri}")
    if grant_out:
        _say(f"  content keys kept in {grant_out} (encrypted)")
    if result.removed_signature:
        _warn("[yellow]warning:[/] the package signature covered the clear bytes and was removed: sign it again "
              f"(arf sign {result.path} --key NAME --name OWNER/AVATAR --version X.Y.Z)")
    else:
        _warn(f"note: sign the protected package now, so the signature covers the encrypted bytes "
              f"(arf sign {result.path} ...)")


def unprotect(
    path: Path = cli.Argument(..., callback=input_file, help="Protected package."),
    key: str | None = cli.Option(None, "--key", help="Your keystore X25519 key (unwraps wrappedKeys)."),
    grant: Path | None = cli.Option(None, "--grant", callback=input_file,
                                      help="A grant file holding the content keys."),
    output: Path = cli.Option(..., "-o", "--output", callback=output_file, help="Clear package to write."),
    partial: bool = cli.Option(False, "--partial", help="Leave items whose key you do not hold protected "
                                 "(default: refuse)."),
    passphrase_file: Path | None = PASSPHRASE_OPT,
    as_json: bool = JSON_OPT,
) -> None:
    """Decrypt protected items with the keys you hold and write a clear package."""
    from arfsec.security import unprotect_package

    ring, _doc = _keys_held(path, key, grant, passphrase_file)
    try:
        with progress("unprotecting", not as_json, total=size_of(path)):
            result = unprotect_package(path, output, ring, partial=partial)
    finally:
        ring.wipe()
    if as_json:
        emit_json({"ok": True, **result.to_dict()})
        return
    _say(f"unprotected {len(result.items)} item(s) of {path} into {result.path}")
    if result.kept:
        _warn(f"[yellow]note:[/] {len(result.kept)} item(s) stay protected (no key held): {result.kept}")
    if result.removed_signature:
        _warn("[yellow]warning:[/] the package signature no longer matches and was removed")


# --- grants --------------------------------------------------------------------------------


@grant_app.command("export")
def grant_export(
    path: Path = cli.Argument(..., callback=input_file, help="Protected package whose wrapped keys name your key."),
    key: str = cli.Option(..., "--key", help="Your keystore X25519 key."),
    output: Path = cli.Option(..., "-o", "--output", callback=output_file, help="Grant file to write (mode 0600)."),
    grant_passphrase_file: Path | None = cli.Option(
        None, "--grant-passphrase-file", callback=input_file,
        help="Passphrase for the new grant (else $ARFSEC_PASSPHRASE, else a prompt)."),
    force: bool = cli.Option(False, "--force", help="Replace an existing grant file."),
    passphrase_file: Path | None = PASSPHRASE_OPT,
    as_json: bool = JSON_OPT,
) -> None:
    """Unwrap the package's content keys for your key into an encrypted grant file."""
    from arfsec.security import NotLicensed, write_grant

    if output.exists() and not force:
        raise UsageError(f"{output} exists; pass --force to replace it")
    ring, doc = _keys_held(path, key, None, passphrase_file)
    try:
        configs = doc.structure.protectionConfigurations or []
        if not configs:
            raise UsageError(f"{path} has no protected items")
        if not len(ring):
            raise NotLicensed(f"{path} wraps no content key to your key {key!r}", kid=configs[0].kid)
        avatar_id = doc.metadata.id
        info = write_grant(output, ring, passphrase=new_passphrase(f"grant {str(output)!r}", grant_passphrase_file,
                                                             option="--grant-passphrase-file"),
                           avatar_id=avatar_id if isinstance(avatar_id, str) else None, overwrite=force)
    finally:
        ring.wipe()
    if as_json:
        emit_json({"ok": True, **info.to_dict()})
    else:
        _say(f"wrote grant {info.path} with {len(info.kids)} content key(s) for avatar {info.avatar_id}")


@grant_app.command("show")
def grant_show(
    grant: Path = cli.Argument(..., callback=input_file, help="Grant file."),
    as_json: bool = JSON_OPT,
) -> None:
    """List a grant's avatar and kids (no passphrase: the keys stay encrypted)."""
    from arfsec.security import grant_info

    info = grant_info(grant)
    if as_json:
        emit_json({"ok": True, **info.to_dict()})
        return
    _say(f"{info.path}: avatar {info.avatar_id}, created {info.created}, {len(info.kids)} key(s)")
    for kid in info.kids:
        _say(f"  kid {kid}")


def register(app: cli.App) -> None:
    app.command()(protect)
    app.command()(unprotect)
    app.add_typer(grant_app, name="grant")
