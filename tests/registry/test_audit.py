"""The audit log (SECURITY.md 10 D11): every publish, yank, ACL change, token event and licence
event appears once with actor, time and digest; `arf registry audit verify` detects an edited,
a deleted and a truncated line. Against real servers on both engine pairs."""

from __future__ import annotations

import json
import subprocess
import sys

import sqlalchemy as sa

from registry import db as regdb
from tests.registry import helpers
from tests.registry.people import Person


def _verify(srv) -> tuple[int, dict]:
    args = [sys.executable, "-m", "arfsec", "registry", "audit", "verify", "--data", str(srv.data_dir), "--json"]
    if srv.database:
        args += ["--database", srv.database]
    out = subprocess.run(args, capture_output=True, text=True, timeout=120)
    return out.returncode, json.loads(out.stdout)


def test_d11_every_event_is_logged_once_and_the_chain_verifies(fresh, sample_package, tmp_path):
    srv = fresh().start()
    alice, bob = Person.create(srv, "alice"), Person.create(srv, "bob")
    name, data = alice.package(sample_package, tmp_path, "logged")
    v = alice.publish(data, name, visibility="gated").json()
    with alice.client() as c:
        token = c.post("/api/v1/tokens", json={"scopes": ["read"]}).json()
        c.delete(f"/api/v1/tokens/{token['id']}")
        c.post(f"/api/v1/access/{name}/members", json={"user": bob.name, "role": "allow"})
        c.post(f"/api/v1/packages/{name}/1.0.0/yank", json={"reason": "superseded"})
    with bob.client() as c:
        lic = c.post(f"/api/v1/packages/{name}/1.0.0/licences", json={"days": 2}).json()
        c.post(f"/api/v1/licences/{lic['id']}/revoke")
    sha = f"sha256:{v['sha256']}"
    for action, match in (("publish", {"actor": alice.name, "package": name, "digest": sha}),
                          ("yank", {"actor": alice.name, "package": name, "digest": sha}),
                          ("acl.add", {"actor": alice.name, "package": name}),
                          ("token.create", {"actor": alice.name, "detail__tokenId": token["id"]}),
                          ("token.revoke", {"actor": alice.name, "detail__tokenId": token["id"]}),
                          ("licence.issue", {"actor": bob.name, "digest": sha, "detail__licence": lic["id"]}),
                          ("licence.revoke", {"actor": bob.name, "digest": sha, "detail__licence": lic["id"]})):
        lines = helpers.audit_lines(srv, action=action, **match)
        assert len(lines) == 1, (action, lines)
        assert lines[0]["at"].endswith("Z") and lines[0]["address"] == "127.0.0.1"
    with srv.client() as c:  # the admin reads the log over HTTP; nobody else does
        assert any(x["action"] == "publish" for x in c.get("/api/v1/audit", params={"package": name}).json()["lines"])
    with bob.client() as c:
        assert c.get("/api/v1/audit").status_code == 403
    assert not any(alice.token in json.dumps(x) or token["token"] in json.dumps(x) for x in helpers.audit_lines(srv))
    code, report = _verify(srv)
    assert code == 0 and report["ok"] is True and report["lines"] == len(helpers.audit_lines(srv))


def _edit(srv, statement) -> None:
    database = regdb.Database(srv.database or regdb.sqlite_url(srv.data_dir))
    try:
        with database.write() as conn:
            conn.execute(statement)
    finally:
        database.dispose()


def test_d11_an_edited_line_is_detected(fresh, sample_package, tmp_path):
    srv = fresh().start()
    alice = Person.create(srv, "alice")
    name, data = alice.package(sample_package, tmp_path, "edited")
    alice.publish(data, name)
    line = helpers.audit_lines(srv, action="publish")[0]
    srv.stop()
    _edit(srv, sa.update(regdb.audit_log).where(regdb.audit_log.c.seq == line["seq"]).values(actor="mallory"))
    code, report = _verify(srv)
    assert code == 4 and report["ok"] is False
    assert [p["problem"] for p in report["problems"]] == ["edited"] and report["problems"][0]["seq"] == line["seq"]


def test_d11_a_deleted_line_is_detected(fresh, sample_package, tmp_path):
    srv = fresh().start()
    alice = Person.create(srv, "alice")
    name, data = alice.package(sample_package, tmp_path, "deleted")
    alice.publish(data, name)
    with alice.client() as c:
        c.post("/api/v1/tokens", json={"scopes": ["read"]})  # a line after the publish
    line = helpers.audit_lines(srv, action="publish")[0]
    srv.stop()
    _edit(srv, sa.delete(regdb.audit_log).where(regdb.audit_log.c.seq == line["seq"]))
    code, report = _verify(srv)
    assert code == 4 and {p["problem"] for p in report["problems"]} == {"gap", "chain"}


def test_d11_lines_deleted_from_the_end_are_detected(fresh, sample_package, tmp_path):
    srv = fresh().start()
    alice = Person.create(srv, "alice")
    last = helpers.audit_lines(srv)[-1]
    srv.stop()
    _edit(srv, sa.delete(regdb.audit_log).where(regdb.audit_log.c.seq == last["seq"]))
    code, report = _verify(srv)
    assert code == 4 and [p["problem"] for p in report["problems"]] == ["truncated"]
    assert alice.name  # the account whose creation was erased from the log
