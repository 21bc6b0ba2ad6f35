"""Registry commands: `login`, `logout`, `whoami`, `publish`, `pull`, `search`, `info`, `yank`, `keys register`.

The registry is `--registry URL`, else `$ARFSEC_REGISTRY`, else the one logged into last.
Tokens are read from stdin (`--token-stdin`), never from an argument, and stored sealed under
the keystore passphrase (`--passphrase-file`, `$ARFSEC_PASSPHRASE`, or a prompt at a terminal;
without any of them the command fails at once, exit 6). Reads (`pull`, `search`, `info`) go
without the token unless the registry asks for it. Paths (the package, `--root`,
`--passphrase-file`, `pull -o`) are checked while the command line is parsed, before anything
is sent. Exit codes are the library's: 0 ok, 1 bad input or transport, 2 usage (not logged
in, a path that cannot be used), 3 untrusted signer, 4 refused by TUF or by signature
verification, 6 credentials (no or wrong passphrase, unknown key, a token the registry refuses).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from arfsec.cli import _typed as cli
from arfsec.cli._output import emit_json, err, human_size, out
from arfsec.cli._paths import input_file, output_file
from arfsec.errors import UsageError

if TYPE_CHECKING:
    from arfsec.client import Session

JSON_OPT = cli.Option(False, "--json", help="Machine-readable output on stdout.")
REGISTRY_OPT = cli.Option(None, "--registry", help="Registry URL (default: $ARFSEC_REGISTRY, else the last login).")
PASSPHRASE_OPT = cli.Option(
    None, "--passphrase-file", callback=input_file,
    help="Read the passphrase sealing the token from this file (else $ARFSEC_PASSPHRASE, "
    "else a prompt).")


def _say(message: str) -> None:
    out.print(message, emoji=False, markup=True)


def _passphrase_source(file: Path | None) -> Callable[[], bytes]:
    """The passphrase sealing the token, asked for only when the token is needed."""

    def get() -> bytes:
        from arfsec.cli._secrets import passphrase

        value = passphrase("the registry token", file, prompt="Passphrase (seals the registry token)")
        if not value:
            raise UsageError("empty passphrase: tokens are always encrypted at rest")
        return value

    return get


@contextmanager
def _session(registry: str | None, passphrase_file: Path | None) -> Iterator[Session]:
    from arfsec.client import Session

    with Session.open(registry, _passphrase_source(passphrase_file)) as s:
        yield s


@contextmanager
def _transfer(label: str, enabled: bool) -> Iterator[Callable[[int, int], None] | None]:
    """A rich progress bar with bytes and rate on stderr (only on a terminal, never with --json)."""
    if not enabled or not err.is_terminal:
        yield None
        return
    from rich.progress import BarColumn, DownloadColumn, Progress, TextColumn, TimeRemainingColumn, TransferSpeedColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), DownloadColumn(), TransferSpeedColumn(),
                  TimeRemainingColumn(), console=err.console, transient=True) as p:
        task = p.add_task(label, total=None)
        yield lambda done, total: p.update(task, completed=done, total=total)


# --- login / logout / whoami -----------------------------------------------------------------


def login_cmd(
    url: str = cli.Argument(..., help="Registry URL, e.g. http://127.0.0.1:8080"),
    token_stdin: bool = cli.Option(False, "--token-stdin", help="Read the token from stdin (required: never an "
                                     "argument, which ps and shell history would show)."),
    root: Path | None = cli.Option(None, "--root", callback=input_file,
                                     help="The registry's TUF root (from `arf registry init`)."),
    root_sha256: str | None = cli.Option(None, "--root-sha256", help="Or the sha256 of its 1.root.json."),
    passphrase_file: Path | None = PASSPHRASE_OPT,
    as_json: bool = JSON_OPT,
) -> None:
    """Log in: check the token and the TUF root against the registry, then store both (sealed)."""
    from arfsec.client import login

    if not token_stdin:
        raise UsageError("give the token on stdin with --token-stdin (e.g. `arf login URL --token-stdin "
                         "--root root.json < token.txt`)")
    token = sys.stdin.readline(8193).strip()
    if not token:
        raise UsageError("no token on stdin")
    root_bytes = None
    if root is not None:
        from arfsec.limits import DEFAULT_LIMITS

        try:  # read only up to the cap: login refuses a larger root with the limit's name
            with root.open("rb") as f:
                root_bytes = f.read(DEFAULT_LIMITS.tuf_max_root_bytes + 1)
        except OSError as e:
            raise UsageError(f"cannot read {root}: {e.strerror}") from None
    record, who = login(url, token, _passphrase_source(passphrase_file)(), root=root_bytes,
                        root_sha256_hex=root_sha256)
    if as_json:
        emit_json({"ok": True, **record.to_dict(), "scopes": who.get("scopes", [])})
    else:
        _say(f"logged in to {record.url} as [bold]{record.user}[/]; trusted TUF root sha256 {record.root_sha256}")


def logout_cmd(
    registry: str | None = cli.Argument(None, help="Registry URL (default: the last login)."),
    as_json: bool = JSON_OPT,
) -> None:
    """Forget the stored token and trusted metadata of a registry."""
    from arfsec.client import LoginStore

    record = LoginStore().remove(registry)
    if as_json:
        emit_json({"ok": True, "registry": record.url})
    else:
        _say(f"logged out of {record.url}")


def whoami_cmd(registry: str | None = REGISTRY_OPT, passphrase_file: Path | None = PASSPHRASE_OPT,
               as_json: bool = JSON_OPT) -> None:
    """Show the account the stored token belongs to."""
    with _session(registry, passphrase_file) as s:
        who = s.authenticated().whoami()
    if as_json:
        emit_json({"ok": True, "registry": s.login.url, **who})
    else:
        _say(f"{who.get('user')} on {s.login.url} (scopes: {', '.join(map(str, who.get('scopes', []))) or 'none'})")


def keys_register_cmd(
    name: str = cli.Argument(..., help="Keystore signing key to register with the logged-in account."),
    registry: str | None = REGISTRY_OPT,
    passphrase_file: Path | None = PASSPHRASE_OPT,
    as_json: bool = JSON_OPT,
) -> None:
    """Register a keystore key's public half with your registry account: a signing key (what
    publish trusts) or an X25519 key (what released content keys are wrapped to)."""
    from arfsec.security import Keystore

    info = Keystore().info(name)  # a signing key (publish), or an X25519 key (released content keys)
    with _session(registry, passphrase_file) as s:
        answer = s.authenticated().register_key(name, info.public_key.to_pem().decode())
    if as_json:
        emit_json({"ok": True, **answer})
    else:
        _say(f"registered {name} (keyid {answer.get('keyid')}) for {answer.get('user')}")


# --- publish / pull ----------------------------------------------------------------------------


def publish_cmd(
    package: Path = cli.Argument(..., callback=input_file,
                                   help="A signed package (`arf sign --name OWNER/NAME --version V`)."),
    registry: str | None = REGISTRY_OPT,
    passphrase_file: Path | None = PASSPHRASE_OPT,
    as_json: bool = JSON_OPT,
    visibility: str | None = cli.Option(None, "--visibility", help="public, private (owner, maintainers, allow "
                                          "list) or gated (download with a licence after approval). Default: "
                                          "the package's current one, public for a new package."),
) -> None:
    """Upload a signed package (resumable, chunked); the name and version are the signed ones.

    A package in the ISOBMFF form is uploaded as its zip form, which the registry stores: the
    same signed bytes (format decision I13), so what is pulled back verifies with the same keys.
    """
    import tempfile

    from arfsec import container_kind, convert_package
    from arfsec.security import check_package

    if visibility is not None and visibility not in ("public", "private", "gated"):
        raise UsageError("--visibility is public, private or gated", field="visibility")
    result = check_package(package)  # refuse locally what the server would refuse
    if result.error is not None:
        raise result.error
    assert result.manifest is not None
    name, version = result.manifest.name, result.manifest.version
    with tempfile.TemporaryDirectory(prefix="arf-publish-") as tmp:
        upload = package
        if container_kind(package) == "isobmff":  # the registry stores the zip form (the same signed bytes)
            upload = Path(tmp) / f"{package.stem}.arf"
            convert_package(package, upload, to="zip")
        with _session(registry, passphrase_file) as s:
            api = s.authenticated()
            with _transfer(f"publish {name}@{version}", not as_json) as progress:
                answer = api.publish(upload, name=name, version=version, progress=progress, visibility=visibility)
    if as_json:
        emit_json({"ok": True, **answer})
    else:
        _say(f"published [bold]{answer.get('name')}@{answer.get('version')}[/] "
             f"({human_size(int(answer.get('size', 0)))}, sha256 {answer.get('sha256')})")


def pull_cmd(
    ref: str = cli.Argument(..., help="OWNER/NAME[@VERSION] (default: the newest version not yanked)."),
    output: Path | None = cli.Option(None, "-o", "--output", callback=output_file,
                                       help="Where to write the package."),
    lod: str | None = cli.Option(None, "--lod", help="Fetch only this LOD (a partial package)."),
    asset: str | None = cli.Option(None, "--asset", help="The asset of --lod (when several have that LOD)."),
    registry: str | None = REGISTRY_OPT,
    passphrase_file: Path | None = PASSPHRASE_OPT,
    as_json: bool = JSON_OPT,
) -> None:
    """Download through the TUF-signed index, check length and hash, verify the signatures."""
    from arfsec.client import parse_package_ref, pull_package

    name, version = parse_package_ref(ref)
    with _session(registry, passphrase_file) as s, _transfer(f"pull {ref}", not as_json and lod is None) as bar:
        result = s.read(lambda api: pull_package(api, s.index, name, version, output, lod=lod, asset=asset,
                                                 progress=bar))
        grant = _fetch_grant(s, result)
    if as_json:
        emit_json({"ok": True, **result.to_dict(), "grant": grant})
        return
    if grant is not None and grant.get("error"):
        err.print(f"note: no content keys fetched: {grant['error']}", markup=False)
    elif grant is not None:
        _say(f"content keys: {len(grant['kids'])} released into {grant['grant']} (licence {grant['licence']}, "
             f"until {grant['expiresAt']})" + (f"; refused: {', '.join(r['kid'] for r in grant['refused'])}"
                                               if grant["refused"] else ""))
    what = f"LOD {lod} ({len(result.entries)} entries, partial)" if result.partial else "whole package"
    _say(f"pulled [bold]{result.name}@{result.version}[/], {what}: {result.path} ({human_size(result.size)}; "
         f"{human_size(result.bytes_transferred)} transferred)")
    _say(f"  verified: TUF index, {'envelope hash and entries' if result.partial else 'length and sha256'}, "
         f"signatures by {len(result.signers)} trusted key(s)")


def _fetch_grant(s: Session, result: Any) -> dict[str, Any] | None:
    """The keys a pulled package's `keyUri` on this registry releases to the account (FILE.grant)."""
    from arfsec.client import fetch_grant
    from arfsec.errors import ArfError

    if not s.has_token:
        return None
    try:
        return fetch_grant(s.authenticated(), result.name, result.version, result.path, s.passphrase())
    except ArfError as e:  # the package is pulled and verified; only its keys are missing
        return {"grant": None, "kids": [], "licence": None, "expiresAt": None, "refused": [],
                "error": f"{e.message} (exit {e.exit_code})"}


# --- search / info / yank ----------------------------------------------------------------------


def search_cmd(query: str = cli.Argument(..., help="Text to look for."), registry: str | None = REGISTRY_OPT,
               passphrase_file: Path | None = PASSPHRASE_OPT, as_json: bool = JSON_OPT) -> None:
    """Search package names and descriptions."""
    with _session(registry, passphrase_file) as s:
        answer = s.read(lambda api: api.search(query))
    results = answer.get("results", [])
    if as_json:
        emit_json({"ok": True, "results": results})
        return
    if not results:
        _say(f"nothing matches {query!r}")
    for r in results:
        _say(f"{r.get('name'):<40} {r.get('latest') or '-':<12} {str(r.get('description') or '')[:80]}")


def info_cmd(name: str = cli.Argument(..., help="OWNER/NAME"), registry: str | None = REGISTRY_OPT,
             passphrase_file: Path | None = PASSPHRASE_OPT, as_json: bool = JSON_OPT) -> None:
    """Versions (yanked ones marked), signers and their trust, licence summary, LODs and sizes."""
    from arfsec.client import validate_name

    validate_name(name)
    with _session(registry, passphrase_file) as s:
        pkg = s.read(lambda api: api.package(name))
    if as_json:
        emit_json({"ok": True, **pkg})
        return
    versions = pkg.get("versions", [])
    _say(f"[bold]{pkg.get('name', name)}[/] ({len(versions)} version{'s' if len(versions) != 1 else ''})")
    for v in versions:
        _print_version(v)


def _print_version(v: dict[str, Any]) -> None:
    yank = f"  [red]yanked[/]: {v.get('yankReason') or 'no reason given'}" if v.get("yanked") else ""
    _say(f"  {v.get('version')}  {human_size(int(v.get('size') or 0))}  sha256 {str(v.get('sha256'))[:16]}...  "
         f"{v.get('publishedAt', '')}{yank}")
    for sg in v.get("signers", []):
        trust = "registered" if sg.get("registered") else "not registered"
        who = sg.get("user") or ("this registry" if sg.get("role") == "registry" else "no account")
        _say(f"    signer {sg.get('role')}: {sg.get('keyid')} ({who}, {trust})")
    meta = v.get("metadata") or {}
    lic = meta.get("licence") or {}
    if lic:
        _say(f"    licence: {_licence_summary(lic)}")
    for lod in v.get("lods", []):
        _say(f"    LOD {lod.get('asset')}/{lod.get('lod')}: {human_size(int(lod.get('bytes') or 0))} in "
             f"{len(lod.get('entries', []))} entries")
    if v.get("protected"):
        _say(f"    protected items: {', '.join(map(str, v['protected']))}")


# The VRM 1.0 meta fields a user decides by (ECOSYSTEM.md 1.1), in the order they read.
_LICENCE_KEYS = ("avatarPermission", "commercialUsage", "allowRedistribution", "modification", "creditNotation",
                 "licenseUrl")


def _licence_summary(lic: dict[str, Any]) -> str:
    shown = [f"{k}={lic[k]}" for k in _LICENCE_KEYS if k in lic]
    denied = [k[len("allow"):] for k in sorted(lic) if k.startswith("allow") and k != "allowRedistribution"
              and lic[k] is False]
    if denied:
        shown.append("not allowed: " + ", ".join(denied))
    return "; ".join(shown)[:300] or "(no licence fields)"


def yank_cmd(ref: str = cli.Argument(..., help="OWNER/NAME@VERSION"),
             reason: str = cli.Option(..., "--reason", help="Why (shown to everyone who looks)."),
             registry: str | None = REGISTRY_OPT, passphrase_file: Path | None = PASSPHRASE_OPT,
             as_json: bool = JSON_OPT) -> None:
    """Yank a version (PEP 592): still downloadable by exact version, skipped otherwise."""
    from arfsec.client import parse_package_ref

    name, version = parse_package_ref(ref)
    if version is None:
        raise UsageError("yank needs an exact version: OWNER/NAME@VERSION")
    if not reason.strip():
        raise UsageError("--reason must not be empty", field="reason")
    with _session(registry, passphrase_file) as s:
        answer = s.authenticated().yank(name, version, reason)
    if as_json:
        emit_json({"ok": True, **answer})
    else:
        _say(f"yanked {name}@{version}: {reason}")


def register(app: cli.App) -> None:
    from arfsec.cli.security_cmds import keys_app

    app.command("login")(login_cmd)
    app.command("logout")(logout_cmd)
    app.command("whoami")(whoami_cmd)
    app.command("publish")(publish_cmd)
    app.command("pull")(pull_cmd)
    app.command("search")(search_cmd)
    app.command("info")(info_cmd)
    app.command("yank")(yank_cmd)
    keys_app.command("register")(keys_register_cmd)
    from arfsec.cli import access_cmds  # accounts, tokens, access, licences (issue 14)

    access_cmds.register(app)
