"""`arf policy`: explain what a policy decides for a requester and an action."""

from __future__ import annotations

from pathlib import Path

from arfsec.cli import _typed as cli
from arfsec.cli._output import emit_json, err, out
from arfsec.cli._paths import input_file

policy_app = cli.App(help="Evaluate access policies (deny by default).", no_args_is_help=True)


@policy_app.command("check")
def check(
    package: Path = cli.Argument(..., callback=input_file,
                                   help="Avatar package (its metadata and licence are the avatar facts)."),
    claims: Path = cli.Option(..., "--claims", callback=input_file,
                                help='JSON file with the requester\'s claims, e.g. {"subject": "bob", "verified_age": '
                                     '30, "intended_use": ["personal"]}; members: subject, roles, verified_age, '
                                     'licenses, intended_use (docs/formats.md).'),
    action: str = cli.Option(..., "--action",
                               help="read-metadata, download, get-key, animate, redistribute, modify."),
    policy: Path | None = cli.Option(None, "--policy", callback=input_file,
                                       help="Policy file (.json or .toml); default: arfsec's."),
    access: str = cli.Option("private", "--access", help="How the package is published: public, private, gated."),
    owner: str | None = cli.Option(None, "--owner", help="Subject that owns the avatar."),
    allow: list[str] = cli.Option([], "--allow", help="Subject on the allow list (repeatable)."),
    as_json: bool = cli.Option(False, "--json", help="Machine-readable decision on stdout."),
) -> None:
    """Exit 0 when allowed, 5 when denied; the deciding rule and its reason are printed."""
    from arfsec import Package
    from arfsec.errors import UsageError
    from arfsec.policy import ACTIONS, decide, load_request

    if action not in ACTIONS:
        raise UsageError(f"unknown action {action!r}; known: {', '.join(ACTIONS)}")
    rules, settings, req = load_request(claims, access, owner, allow, policy)
    with Package.open(package) as pkg:
        metadata = pkg.document.metadata
    decision = decide(rules, metadata, settings, req, action)
    if as_json:
        emit_json({"ok": decision.allowed, "policy": rules.name, **decision.to_dict()})
    else:
        verdict = "[green]allowed[/]" if decision.allowed else "[red]denied[/]"
        out.print(f"{action}: {verdict} by rule [bold]{decision.rule}[/] ({rules.name})")
        out.print(f"  {decision.reason}")
        if len(decision.matched) > 1:
            err.print(f"  rules that matched: {', '.join(decision.matched)}")
    raise cli.Exit(0 if decision.allowed else 5)


@policy_app.command("show-default")
def show_default(as_json: bool = cli.Option(False, "--json", help="The policy as a JSON object.")) -> None:
    """Print arfsec's default policy (TOML; the format is in docs/policy.md)."""
    import tomllib

    import arfsec

    # read beside the package, not through `importlib.resources`: that imports `arfsec.policy`
    # (pydantic and the document model) to print a text file
    text = (Path(arfsec.__file__).parent / "policy" / "default.toml").read_text(encoding="utf-8")
    if as_json:
        emit_json({"ok": True, "policy": tomllib.loads(text)})
    else:
        cli.echo(text, nl=False)


def register(app: cli.App) -> None:
    app.add_typer(policy_app, name="policy")
