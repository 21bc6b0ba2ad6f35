"""`arf trust add|list|remove`: the public keys `arf verify` trusts ($ARFSEC_HOME/trust).

Adding a key to the trust store is the decision "packages signed by this key are the
owner's": do it once you know whose key it is (its key id, compared out of band). The store
refuses to be read when others can write it (see `arfsec.security.truststore`).
"""

from __future__ import annotations

from pathlib import Path

from arfsec.cli import _typed as cli
from arfsec.cli._output import emit_json, out
from arfsec.cli._paths import input_dir

JSON_OPT = cli.Option(False, "--json", help="Machine-readable output on stdout.")
STORE_OPT = cli.Option(None, "--trust-store", callback=input_dir,
                         help="Trust store directory (default $ARFSEC_HOME/trust).")

trust_app = cli.App(help="The public keys `arf verify` trusts (the trust store).", no_args_is_help=True)


@trust_app.command("add")
def add(
    key: str = cli.Argument(..., help="Public key: a path holding a / (PEM/JWK), a keystore name, or a "
                              "did:key:/file:/https: URI."),
    name: str | None = cli.Option(None, "--name", help="Name in the trust store (default: type and key id)."),
    trust_store: Path | None = STORE_OPT,
    as_json: bool = JSON_OPT,
) -> None:
    """Trust a public key: `arf verify` then reports its signatures as trusted."""
    from arfsec.cli.security_cmds import _public_key_arg
    from arfsec.security import TrustStore

    public, _uri = _public_key_arg(key)
    entry = TrustStore(trust_store).add(public, name=name)
    if as_json:
        emit_json({"ok": True, **entry.to_dict()})
    else:
        out.print(f"trusted {entry.key.type} key {entry.key.keyid} as {entry.name} ({entry.path})", emoji=False)


@trust_app.command("list")
def list_cmd(trust_store: Path | None = STORE_OPT, as_json: bool = JSON_OPT) -> None:
    """List the trusted keys."""
    from arfsec.security import TrustStore

    store = TrustStore(trust_store)
    entries = store.entries()
    if as_json:
        emit_json({"ok": True, "directory": str(store.directory), "keys": [e.to_dict() for e in entries]})
        return
    if not entries:
        out.print(f"no trusted keys in {store.directory} (add one with `arf trust add ./KEY.pem`)", emoji=False)
    for e in entries:
        out.print(f"{e.name:<24} {e.key.type:<8} {e.key.keyid}", emoji=False)


@trust_app.command("remove")
def remove(
    name: str = cli.Argument(..., help="Trust name (as `arf trust list` shows) or key id."),
    trust_store: Path | None = STORE_OPT,
    as_json: bool = JSON_OPT,
) -> None:
    """Stop trusting a key."""
    from arfsec.security import TrustStore

    entry = TrustStore(trust_store).remove(name)
    if as_json:
        emit_json({"ok": True, "removed": entry.to_dict()})
    else:
        out.print(f"no longer trusted: {entry.name} ({entry.key.keyid})", emoji=False)


def register(app: cli.App) -> None:
    app.add_typer(trust_app, name="trust")
