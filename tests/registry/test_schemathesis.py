"""Property-based API testing with schemathesis against the published OpenAPI schema, on the real
server: no request it generates (valid or not) may get a 5xx, and every response must match the
schema (status code, content type, headers, body). Driven through hypothesis directly (the
schemathesis pytest plugin does not load under this pytest)."""

from __future__ import annotations

import os

import pytest

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from schemathesis import checks  # noqa: E402

CHECKS = [checks.not_a_server_error, checks.status_code_conformance, checks.content_type_conformance,
          checks.response_headers_conformance, checks.response_schema_conformance]
EXAMPLES = 25


@pytest.mark.slow
def test_no_server_errors_and_no_schema_violations(server, publisher):
    schema = schemathesis.openapi.from_url(server.url + "/api/v1/openapi.json")
    operations = [result.ok() for result in schema.get_all_operations()]
    assert len(operations) >= 15
    failures: list[str] = []
    calls: list[str] = []
    # routes that act on accounts and credentials by id run as a plain account: with the admin's
    # token, generated ids would revoke the session's admin token or registered keys
    with server.client() as c:
        r = c.post("/api/v1/users", json={"name": f"fuzz{os.urandom(4).hex()}"})
        assert r.status_code == 201, r.text
        plain = r.json()["token"]

    def token_for(op) -> str:
        path = op.path
        return plain if path.startswith(("/api/v1/tokens", "/api/v1/users")) or path.endswith("/revoke") \
            else server.token

    def runner(op):
        token = token_for(op)

        @given(case=op.as_strategy())
        @settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), database=None)
        def run(case) -> None:
            calls.append(op.label)
            case.call_and_validate(base_url=server.url, headers={"Authorization": f"Bearer {token}"},
                                   checks=CHECKS)

        return run

    for op in operations:
        run = runner(op)
        try:
            run()
        except Exception as e:  # collect every operation's failure, then report them all
            failures.append(f"{op.label}: {type(e).__name__}: {str(e)[:1500]}")
    assert failures == [], "\n\n".join(failures)
    assert len(calls) >= len(operations) * 5  # every operation was really exercised
