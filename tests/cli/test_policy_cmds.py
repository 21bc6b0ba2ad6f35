import json

from click.testing import CliRunner

from arfsec.cli import app

runner = CliRunner()


def _claims(tmp_path, **c):
    p = tmp_path / "claims.json"
    p.write_text(json.dumps(c))
    return str(p)


def test_policy_check_allows_and_denies_with_exit_codes(small_sample, tmp_path):
    res = runner.invoke(app, ["policy", "check", str(small_sample), "--claims", _claims(tmp_path, subject="bob"),
                              "--action", "animate", "--access", "public", "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["allowed"] and d["rule"] == "animate-everyone"
    res = runner.invoke(app, ["policy", "check", str(small_sample), "--claims",
                              _claims(tmp_path, subject="bob", intended_use=["commercial"]), "--action", "animate",
                              "--access", "public"])
    assert res.exit_code == 5
    assert "license-non-commercial" in res.stdout and "personal non-profit" in res.stdout
    res = runner.invoke(app, ["policy", "check", str(small_sample), "--claims", _claims(tmp_path, subject="bob"),
                              "--action", "download"])  # private by default
    assert res.exit_code == 5 and "private-avatar" in res.stdout


def test_policy_check_usage_and_bad_claims(small_sample, tmp_path):
    res = runner.invoke(app, ["policy", "check", str(small_sample), "--claims", _claims(tmp_path), "--action", "fly"])
    assert res.exit_code == 2
    res = runner.invoke(app, ["policy", "check", str(small_sample), "--claims", _claims(tmp_path, age=40),
                              "--action", "download", "--json"])
    assert res.exit_code == 1 and "age" in json.loads(res.stdout)["message"]


def test_custom_policy_file(small_sample, tmp_path):
    pol = tmp_path / "p.toml"
    pol.write_text('name = "mine"\n[[rules]]\nid = "all"\neffect = "allow"\nactions = ["*"]\nreason = "open"\n')
    res = runner.invoke(app, ["policy", "check", str(small_sample), "--claims", _claims(tmp_path), "--action",
                              "get-key", "--policy", str(pol), "--json"])
    assert res.exit_code == 0 and json.loads(res.stdout)["policy"] == "mine"
    shown = runner.invoke(app, ["policy", "show-default"])
    assert "adult-content-needs-verified-adult" in shown.stdout
