"""Abuse limits (SECURITY.md 10 D8) on a real server with small limits, on both engine pairs:
429 `TOOMANYREQUESTS` with `Retry-After`, per address, per token, and a lockout after failed
authentications that holds even for a valid token; nothing moves."""

from __future__ import annotations

from tests.registry import helpers
from tests.registry.people import error


def test_d8_requests_over_the_per_address_rate_are_429_with_retry_after(fresh):
    srv = fresh("--rate-per-address", "20").start()
    codes = []
    with srv.client(None) as c:
        for _ in range(25):
            codes.append(c.get("/api/v1/search", params={"q": "x"}).status_code)
        r = c.get("/api/v1/registry")
    assert codes[:19].count(200) == 19 and codes[-1] == 429  # the readiness probe counted too
    assert r.status_code == 429 and error(r)["code"] == "TOOMANYREQUESTS"
    assert 1 <= int(r.headers["retry-after"]) <= 60


def test_d8_requests_over_the_per_token_rate_are_429(fresh):
    srv = fresh("--rate-per-token", "5").start()
    with srv.client() as c:
        codes = [c.get("/api/v1/whoami").status_code for _ in range(8)]
    assert codes == [200] * 5 + [429] * 3
    with srv.client(None) as c:  # another caller (no token) is not held up
        assert c.get("/api/v1/registry").status_code == 200


def test_d8_guessing_tokens_locks_the_address_out(fresh):
    srv = fresh("--auth-failures-per-minute", "5").start()
    before = helpers.state(srv)
    with srv.client("arfreg_guess") as c:
        codes = [c.get("/api/v1/whoami").status_code for _ in range(8)]
    assert codes == [401] * 5 + [429] * 3
    with srv.client() as c:  # locked out: even the right token waits
        r = c.get("/api/v1/whoami")
    assert r.status_code == 429 and error(r)["code"] == "TOOMANYREQUESTS" and int(r.headers["retry-after"]) >= 1
    assert helpers.state(srv) == before
    assert len(helpers.audit_lines(srv, action="auth.failed")) == 5  # the lockout bounds the log too
