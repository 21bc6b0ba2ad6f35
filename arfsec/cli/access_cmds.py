"""Access-control commands (issue 14): `arf user`, `arf token`, `arf access`, `arf licence`,
`arf keys unregister`.

All talk to the logged-in registry (`--registry URL`, else `$ARFSEC_REGISTRY`, else the last
login) with the stored token. A token is printed once, when it is made (`arf user create`,
`arf user signup`, `arf token create`), and never again: the registry keeps only its hash.
A refusal by the registry's policy exits 5 naming the rule (`arfsec.errors.PolicyDenied`,
as `arf policy check`); a private package someone cannot see is "not published", exactly like
one that does not exist.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from arfsec.cli import _typed as cli
from arfsec.cli._output import emit_json, out
from arfsec.cli.registry_cmds import JSON_OPT, PASSPHRASE_OPT, REGISTRY_OPT, _session
from arfsec.errors import UsageError

__all__ = ["register"]

user_app = cli.App(name="user", help="Registry accounts: create (admin), list, verify-age, signup.",
                       no_args_is_help=True)
token_app = cli.App(name="token", help="API tokens of your registry account: create, list, revoke.",
                        no_args_is_help=True)
access_app = cli.App(name="access", help="Who may see and download a package: requests for gated "
                         "packages, approvals, visibility, maintainers and the allow list.", no_args_is_help=True)
licence_app = cli.App(name="licence", help="Download licences: take one for a version, list, revoke.",
                          no_args_is_help=True)


def _say(message: str) -> None:
    out.print(message, emoji=False, markup=False, highlight=False)


def _authed(registry: str | None, passphrase_file: Path | None, call: Any) -> Any:
    with _session(registry, passphrase_file) as s:
        return call(s.authenticated())


# --- arf user ------------------------------------------------------------------------------------


@user_app.command("create")
def user_create(
    name: str = cli.Argument(..., help="The new account's name (its namespace: NAME/...)."),
    verified_age: int | None = cli.Option(None, "--verified-age", help="An age you verified (policy fact)."),
    admin: bool = cli.Option(False, "--admin", help="Make the account an administrator."),
    registry: str | None = REGISTRY_OPT, passphrase_file: Path | None = PASSPHRASE_OPT, as_json: bool = JSON_OPT,
) -> None:
    """Create an account (admin token needed); prints its first token once."""
    answer = _authed(registry, passphrase_file, lambda api: api.create_user(name, verified_age=verified_age,
                                                                             admin=admin))
    if as_json:
        emit_json({"ok": True, "user": answer.get("user"), "token": answer.get("token"),
                   "scopes": answer.get("tokenInfo", {}).get("scopes", []),
                   "expiresAt": answer.get("tokenInfo", {}).get("expiresAt")})
        return
    _say(f"created account {answer.get('user')}")
    _say(f"token (shown once, give it to {name}): {answer.get('token')}")


@user_app.command("list")
def user_list(registry: str | None = REGISTRY_OPT, passphrase_file: Path | None = PASSPHRASE_OPT,
              as_json: bool = JSON_OPT) -> None:
    """List the registry's accounts (admin token needed)."""
    users = _authed(registry, passphrase_file, lambda api: api.users()).get("users", [])
    if as_json:
        emit_json({"ok": True, "users": users})
        return
    for u in users:
        age = u.get("verifiedAge")
        _say(f"{u.get('user'):<32} {'admin' if u.get('admin') else 'user':<6} "
             f"verified age: {age if age is not None else '-'}")


@user_app.command("verify-age")
def user_verify_age(
    name: str = cli.Argument(..., help="The account."),
    age: int = cli.Argument(..., help="The age you verified (0-150); -1 clears it."),
    registry: str | None = REGISTRY_OPT, passphrase_file: Path | None = PASSPHRASE_OPT, as_json: bool = JSON_OPT,
) -> None:
    """Record an age an administrator verified: the policy's requester.verified_age."""
    answer = _authed(registry, passphrase_file, lambda api: api.set_verified_age(name, None if age < 0 else age))
    if as_json:
        emit_json({"ok": True, **answer})
    else:
        _say(f"{answer.get('user')}: verified age {answer.get('verifiedAge')}")


@user_app.command("signup")
def user_signup(
    url: str = cli.Argument(..., help="Registry URL (the server must run with --allow-signup)."),
    name: str = cli.Argument(..., help="The account name you want."),
    as_json: bool = JSON_OPT,
) -> None:
    """Self-service sign-up; prints the new account's first token once (then: arf login)."""
    from arfsec.client import RegistryClient

    with RegistryClient(url) as api:
        answer = api.signup(name)
    if as_json:
        emit_json({"ok": True, "user": answer.get("user"), "token": answer.get("token")})
        return
    _say(f"created account {answer.get('user')}")
    _say(f"token (shown once; log in with it: arf login {url} --token-stdin --root ROOT.json): "
         f"{answer.get('token')}")


# --- arf token -----------------------------------------------------------------------------------


@token_app.command("create")
def token_create(
    scope: list[str] = cli.Option(["read"], "--scope", help="read, publish:OWNER/*, publish:OWNER/NAME or admin "
                                    "(repeat for several); only scopes your token holds."),
    days: int | None = cli.Option(None, "--days", help="Lifetime in days (default 90, at most 366)."),
    name: str | None = cli.Option(None, "--name", help="A label to recognise it by in `arf token list`."),
    registry: str | None = REGISTRY_OPT, passphrase_file: Path | None = PASSPHRASE_OPT, as_json: bool = JSON_OPT,
) -> None:
    """Create a token for your account; printed once."""
    answer = _authed(registry, passphrase_file, lambda api: api.create_token(list(scope), name=name, days=days))
    if as_json:
        emit_json({"ok": True, **answer})
        return
    _say(f"token {answer.get('id')} ({' '.join(answer.get('scopes', []))}; expires {answer.get('expiresAt')})")
    _say(f"token (shown once): {answer.get('token')}")


@token_app.command("list")
def token_list(registry: str | None = REGISTRY_OPT, passphrase_file: Path | None = PASSPHRASE_OPT,
               as_json: bool = JSON_OPT) -> None:
    """Your tokens (never their values)."""
    tokens = _authed(registry, passphrase_file, lambda api: api.tokens()).get("tokens", [])
    if as_json:
        emit_json({"ok": True, "tokens": tokens})
        return
    for t in tokens:
        state = "revoked" if t.get("revoked") else f"expires {t.get('expiresAt') or 'never'}"
        mark = " (this one)" if t.get("current") else ""
        _say(f"{t.get('id'):>5}  {t.get('name') or '-':<16} {' '.join(t.get('scopes', [])):<40} {state}{mark}")


@token_app.command("revoke")
def token_revoke(token_id: int = cli.Argument(..., help="The token's id (arf token list)."),
                 registry: str | None = REGISTRY_OPT, passphrase_file: Path | None = PASSPHRASE_OPT,
                 as_json: bool = JSON_OPT) -> None:
    """Revoke a token: refused on every request from now on."""
    answer = _authed(registry, passphrase_file, lambda api: api.revoke_token(token_id))
    if as_json:
        emit_json({"ok": True, **answer})
    else:
        _say(f"revoked token {token_id}")


# --- arf access ----------------------------------------------------------------------------------


def _print_access(info: dict[str, Any]) -> None:
    _say(f"{info.get('name')}: {info.get('visibility')}")
    if info.get("maintainers"):
        _say(f"  maintainers: {', '.join(info['maintainers'])}")
    if info.get("allow"):
        _say(f"  allow list: {', '.join(info['allow'])}")
    for r in info.get("requests", []):
        msg = f": {r.get('message')}" if r.get("message") else ""
        _say(f"  request by {r.get('user')}: {r.get('status')}{msg}")


def _access_cmd(call: Any, as_json: bool, registry: str | None, passphrase_file: Path | None) -> None:
    info = _authed(registry, passphrase_file, call)
    if as_json:
        emit_json({"ok": True, **info})
    else:
        _print_access(info)


def _name(name: str) -> str:
    from arfsec.client import validate_name

    validate_name(name)
    return name


@access_app.command("request")
def access_request(name: str = cli.Argument(..., help="OWNER/NAME of a gated package."),
                   message: str | None = cli.Option(None, "--message", help="Why you ask (the owner reads it)."),
                   registry: str | None = REGISTRY_OPT, passphrase_file: Path | None = PASSPHRASE_OPT,
                   as_json: bool = JSON_OPT) -> None:
    """Ask the owner of a gated package for access."""
    _access_cmd(lambda api: api.request_access(_name(name), message), as_json, registry, passphrase_file)


@access_app.command("list")
def access_list(name: str = cli.Argument(..., help="OWNER/NAME"), registry: str | None = REGISTRY_OPT,
                passphrase_file: Path | None = PASSPHRASE_OPT, as_json: bool = JSON_OPT) -> None:
    """Visibility, members and access requests (owners see all requests, others their own)."""
    _access_cmd(lambda api: api.access(_name(name)), as_json, registry, passphrase_file)


@access_app.command("approve")
def access_approve(name: str = cli.Argument(..., help="OWNER/NAME"), user: str = cli.Argument(...),
                   registry: str | None = REGISTRY_OPT, passphrase_file: Path | None = PASSPHRASE_OPT,
                   as_json: bool = JSON_OPT) -> None:
    """Approve USER's request: they may then take a download licence."""
    _access_cmd(lambda api: api.decide_access(_name(name), user, approve=True), as_json, registry, passphrase_file)


@access_app.command("reject")
def access_reject(name: str = cli.Argument(..., help="OWNER/NAME"), user: str = cli.Argument(...),
                  registry: str | None = REGISTRY_OPT, passphrase_file: Path | None = PASSPHRASE_OPT,
                  as_json: bool = JSON_OPT) -> None:
    """Reject USER's request."""
    _access_cmd(lambda api: api.decide_access(_name(name), user, approve=False), as_json, registry, passphrase_file)


@access_app.command("visibility")
def access_visibility(name: str = cli.Argument(..., help="OWNER/NAME"),
                      visibility: str = cli.Argument(..., help="public, private or gated"),
                      registry: str | None = REGISTRY_OPT, passphrase_file: Path | None = PASSPHRASE_OPT,
                      as_json: bool = JSON_OPT) -> None:
    """Change a package's visibility (a package that was public cannot become private)."""
    if visibility not in ("public", "private", "gated"):
        raise UsageError("visibility is public, private or gated", field="visibility")
    _access_cmd(lambda api: api.set_visibility(_name(name), visibility), as_json, registry, passphrase_file)


@access_app.command("grant")
def access_grant(name: str = cli.Argument(..., help="OWNER/NAME"), user: str = cli.Argument(...),
                 maintainer: bool = cli.Option(False, "--maintainer", help="As a maintainer (publishes, manages "
                                                 "access) rather than on the allow list."),
                 registry: str | None = REGISTRY_OPT, passphrase_file: Path | None = PASSPHRASE_OPT,
                 as_json: bool = JSON_OPT) -> None:
    """Put USER on the package's allow list (or make them a maintainer)."""
    role = "maintainer" if maintainer else "allow"
    _access_cmd(lambda api: api.set_member(_name(name), user, role, add=True), as_json, registry, passphrase_file)


@access_app.command("remove")
def access_remove(name: str = cli.Argument(..., help="OWNER/NAME"), user: str = cli.Argument(...),
                  maintainer: bool = cli.Option(False, "--maintainer", help="Remove a maintainer."),
                  registry: str | None = REGISTRY_OPT, passphrase_file: Path | None = PASSPHRASE_OPT,
                  as_json: bool = JSON_OPT) -> None:
    """Take USER off the allow list (or the maintainers)."""
    role = "maintainer" if maintainer else "allow"
    _access_cmd(lambda api: api.set_member(_name(name), user, role, add=False), as_json, registry, passphrase_file)


# --- arf licence ---------------------------------------------------------------------------------


@licence_app.command("take")
def licence_take(ref: str = cli.Argument(..., help="OWNER/NAME@VERSION"),
                 days: int = cli.Option(30, "--days", help="How long it lasts (1-365 days)."),
                 registry: str | None = REGISTRY_OPT, passphrase_file: Path | None = PASSPHRASE_OPT,
                 as_json: bool = JSON_OPT) -> None:
    """Take a download licence for one version (a gated package needs the owner's approval)."""
    from arfsec.client import parse_package_ref

    name, version = parse_package_ref(ref)
    if version is None:
        raise UsageError("a licence is for one version: OWNER/NAME@VERSION")
    answer = _authed(registry, passphrase_file, lambda api: api.take_licence(name, version, days))
    if as_json:
        emit_json({"ok": True, **answer})
    else:
        _say(f"licence {answer.get('id')} for {answer.get('name')}@{answer.get('version')}, "
             f"expires {answer.get('expiresAt')}")


@licence_app.command("list")
def licence_list(registry: str | None = REGISTRY_OPT, passphrase_file: Path | None = PASSPHRASE_OPT,
                 as_json: bool = JSON_OPT) -> None:
    """Licences you hold, and licences others hold for your packages."""
    lics = _authed(registry, passphrase_file, lambda api: api.licences()).get("licences", [])
    if as_json:
        emit_json({"ok": True, "licences": lics})
        return
    for x in lics:
        state = "live" if x.get("live") else ("revoked" if x.get("revoked") else "expired")
        _say(f"{x.get('id')}  {x.get('name')}@{x.get('version')}  {x.get('user')}  {state} "
             f"(expires {x.get('expiresAt')})")


@licence_app.command("revoke")
def licence_revoke(licence_id: str = cli.Argument(..., metavar="ID", help="The licence id (arf licence list)."),
                   registry: str | None = REGISTRY_OPT, passphrase_file: Path | None = PASSPHRASE_OPT,
                   as_json: bool = JSON_OPT) -> None:
    """Revoke a licence: its holder's next download is refused."""
    answer = _authed(registry, passphrase_file, lambda api: api.revoke_licence(licence_id))
    if as_json:
        emit_json({"ok": True, **answer})
    else:
        _say(f"revoked licence {licence_id} ({answer.get('name')}@{answer.get('version')})")


# --- arf keys unregister --------------------------------------------------------------------------


def keys_unregister(keyid: str = cli.Argument(..., help="The registered key's id (arf info, GET /api/v1/keys)."),
                    registry: str | None = REGISTRY_OPT, passphrase_file: Path | None = PASSPHRASE_OPT,
                    as_json: bool = JSON_OPT) -> None:
    """Revoke a signing key registered to your account: publish refuses it from now on, and
    pulls stop trusting versions only it signed (rotate: register the new key first)."""
    answer = _authed(registry, passphrase_file, lambda api: api.revoke_key(keyid))
    if as_json:
        emit_json({"ok": True, **answer})
    else:
        _say(f"revoked registered key {answer.get('keyid')} ({answer.get('name')}, {answer.get('user')})")


def register(app: cli.App) -> None:
    from arfsec.cli.security_cmds import keys_app

    app.add_typer(user_app, name="user")
    app.add_typer(token_app, name="token")
    app.add_typer(access_app, name="access")
    app.add_typer(licence_app, name="licence")
    keys_app.command("unregister")(keys_unregister)
