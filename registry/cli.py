"""`arf registry init|serve|gc`: loaded by `arf` through the `arfsec.cli` entry point.

Only typer is imported at load time (`arf --help` stays fast); each command imports the server
inside its body.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import typer

if TYPE_CHECKING:
    from registry.settings import Settings

__all__ = ["register"]

DEFAULT_BIN_BITS = 11  # registry.tufrepo.DEFAULT_BIN_BITS, not imported here (tuf is heavy); a test pins both

DATA_OPT = typer.Option(..., "--data", help="The registry's directory (keys, staging, SQLite and blobs by default).")
DB_OPT = typer.Option(None, "--database", help="SQLAlchemy URL; postgresql://... uses psycopg 3. "
                      "Default: SQLite in DATA.")
BLOBS_OPT = typer.Option(None, "--blobs", help="s3://BUCKET[/PREFIX] (endpoint and credentials from the AWS_* "
                         "variables) or a directory. Default: files in DATA/blobs.")


def _settings(data: Path, database: str | None, blobs: str | None, **limits: int | None) -> Settings:
    from arfsec import DEFAULT_LIMITS
    from registry.settings import Settings

    changes = {k: v for k, v in limits.items() if v is not None}
    return Settings(data_dir=data, database_url=database, blobs_url=blobs,
                    limits=DEFAULT_LIMITS.with_(**changes) if changes else DEFAULT_LIMITS)


def init(
    data: Path = DATA_OPT,
    database: str | None = DB_OPT,
    admin: str = typer.Option("admin", "--admin", help="Name of the first (admin) account."),
    root_keys: int = typer.Option(1, "--root-keys", help="Number of TUF root keys."),
    root_threshold: int = typer.Option(1, "--root-threshold", help="Root signatures a new root needs."),
    root_key_out: Path | None = typer.Option(None, "--root-key-out", help="Write the root private keys here "
                                             "(to keep them offline) instead of DATA/keys."),
    bin_bits: int = typer.Option(DEFAULT_BIN_BITS, "--bin-bits", help="Succinct hashed bins: 2^N delegated roles "
                                 "(docs/registry.md, Choosing --bin-bits)."),
    as_json: bool = typer.Option(False, "--json", help="Print {adminToken, root} as JSON."),
) -> None:
    """Create a registry: TUF keys and metadata, the schema, the admin account and its first token."""
    from registry.service import init_registry
    from registry.settings import Settings

    settings = Settings(data_dir=data, database_url=database)
    try:
        token, root = init_registry(settings, admin=admin, root_keys=root_keys, root_threshold=root_threshold,
                                    root_out=root_key_out, bit_length=bin_bits)
    except (FileExistsError, ValueError) as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None
    if as_json:
        typer.echo(json.dumps({"adminToken": token, "root": str(root)}))
    else:
        typer.echo(f"registry created in {data}")
        typer.echo(f"initial TUF root: {root}  (give it to clients: arf login URL --root {root})")
        typer.echo(f"admin token (shown once, store it now): {token}")


def serve(
    data: Path = DATA_OPT,
    database: str | None = DB_OPT,
    blobs: str | None = BLOBS_OPT,
    host: str = typer.Option("127.0.0.1", "--host", help="Address to listen on."),
    port: int = typer.Option(8470, "--port", help="Port to listen on (0: any free port)."),
    max_package_bytes: int | None = typer.Option(None, "--max-package-bytes", help="Per-package size limit."),
    max_owner_bytes: int | None = typer.Option(None, "--max-owner-bytes", help="Per-owner total size limit."),
    timestamp_expiry: int = typer.Option(86400, "--timestamp-expiry", help="TUF timestamp lifetime (seconds)."),
    refresh_interval: float = typer.Option(300.0, "--refresh-interval", help="How often the refresh job looks "
                                           "at expiries (seconds)."),
    presign_seconds: int = typer.Option(60, "--presign-seconds", help="Lifetime of presigned S3 download URLs."),
    log_level: str = typer.Option("info", "--log-level", help="uvicorn log level."),
    allow_signup: bool = typer.Option(False, "--allow-signup", help="Let anyone create an account "
                                      "(POST /api/v1/signup, arf user signup)."),
    policy: Path | None = typer.Option(None, "--policy", help="The policy every read is decided by (TOML or "
                                       "JSON; default: arfsec's default policy)."),
    rate_per_address: int = typer.Option(6000, "--rate-per-address", help="Requests per minute from one address."),
    rate_per_token: int = typer.Option(6000, "--rate-per-token", help="Requests per minute with one token."),
    auth_failures: int = typer.Option(30, "--auth-failures-per-minute", help="Failed authentications per minute "
                                      "from one address before it is locked out (429) for the rest of the minute."),
) -> None:
    """Serve the registry's HTTP API and TUF repository with uvicorn."""
    import dataclasses

    import uvicorn

    from registry.app import create_app
    from registry.service import Registry
    from registry.tufrepo import Expiry

    settings = dataclasses.replace(
        _settings(data, database, blobs, registry_max_package_bytes=max_package_bytes,
                  registry_max_owner_bytes=max_owner_bytes),
        expiry=Expiry(timestamp=timestamp_expiry), refresh_interval=refresh_interval,
        presign_seconds=presign_seconds, allow_signup=allow_signup, policy_file=policy,
        rate_per_address=rate_per_address, rate_per_token=rate_per_token, auth_failures_per_minute=auth_failures)
    try:
        registry = Registry(settings)
    except FileNotFoundError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None
    registry.start_refresh_job()
    try:
        uvicorn.run(create_app(registry), host=host, port=port, log_level=log_level, access_log=False)
    finally:
        registry.close()


def gc(
    data: Path = DATA_OPT,
    database: str | None = DB_OPT,
    blobs: str | None = BLOBS_OPT,
    grace: float = typer.Option(3600.0, "--grace", help="Leave orphan blobs younger than this (seconds)."),
    upload_expiry: float = typer.Option(86400.0, "--upload-expiry", help="Remove uploads idle this long (seconds)."),
    scrub: bool = typer.Option(False, "--scrub", help="Also hash every stored blob and refuse corrupt ones."),
    as_json: bool = typer.Option(False, "--json", help="Print what was removed as JSON."),
) -> None:
    """Remove orphan blobs and stale uploads (and with --scrub, find corrupt blobs)."""
    from registry.gc import collect
    from registry.service import Registry

    registry = Registry(_settings(data, database, blobs))
    try:
        report = collect(registry, grace=grace, upload_expiry=upload_expiry, scrub=scrub)
    finally:
        registry.close()
    if as_json:
        typer.echo(json.dumps(report))
    else:
        typer.echo(f"removed {len(report['orphanBlobs'])} orphan blobs, {len(report['staleUploads'])} stale uploads"
                   + (f"; {len(report['corruptBlobs'])} corrupt blobs" if scrub else ""))


def audit_verify(
    data: Path = DATA_OPT,
    database: str | None = DB_OPT,
    as_json: bool = typer.Option(False, "--json", help="Print {ok, lines, head, problems} as JSON."),
) -> None:
    """Check the audit log's hash chain: an edited, inserted or deleted line is reported (exit 4)."""
    from registry import audit
    from registry.db import Database

    settings = _settings(data, database, None)
    if not settings.data_dir.is_dir() and database is None:
        typer.echo(f"error: {data} is not a registry directory", err=True)
        raise typer.Exit(2)
    db = Database(settings.effective_database_url)
    try:
        with db.read() as conn:
            report = audit.verify(conn)
    finally:
        db.dispose()
    if as_json:
        typer.echo(json.dumps({"ok": report["ok"], "lines": report["lines"], "head": report["head"],
                               "problems": report["problems"]}))
    else:
        for p in report["problems"]:
            typer.echo(f"line {p['seq']}: {p['message']}")
        state = "intact" if report["ok"] else "BROKEN"
        typer.echo(f"audit log {state}: {report['lines']} lines; head {report['head']['seq']} "
                   f"sha256 {report['head']['hash']} (keep this hash elsewhere to detect a rewritten log)")
    if not report["ok"]:
        raise typer.Exit(4)


def register(app: typer.Typer) -> None:
    group = typer.Typer(name="registry", help="Run a registry: init, serve, gc, audit.", no_args_is_help=True)
    group.command("init")(init)
    group.command("serve")(serve)
    group.command("gc")(gc)
    audit_group = typer.Typer(name="audit", help="The registry's hash-chained audit log.", no_args_is_help=True)
    audit_group.command("verify")(audit_verify)
    group.add_typer(audit_group, name="audit")
    app.add_typer(group, name="registry")
