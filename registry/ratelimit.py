"""Abuse limits (SECURITY.md 10 D8): sliding one-minute windows per source address and per
token, and a tighter one on failed authentications per address.

In this order, before a request reaches a route:
1. an address that failed authentication `auth_failures_per_minute` times in the last minute
   is locked out: every request from it is 429 until the oldest failure is a minute old (a
   token guesser gets a few dozen guesses a minute, whatever token it tries);
2. more than `rate_per_address` requests in a minute from one address: 429;
3. more than `rate_per_token` requests in a minute with one bearer token (counted by the
   token's SHA-256, never the token): 429.
Every 429 is `TOOMANYREQUESTS` with `Retry-After` in whole seconds. Windows are per server
process (in memory); with N processes behind one address the bound is N times the setting,
which the docs state. Failed authentications are counted by the app (`note_auth_failure`).
"""

from __future__ import annotations

import hashlib
import math
import threading
import time
from collections import deque

__all__ = ["RateLimiter"]

WINDOW = 60.0
_MAX_KEYS = 100_000  # bound on tracked keys; the oldest are forgotten first


class _Windows:
    def __init__(self, limit: int) -> None:
        self.limit = limit
        self.hits: dict[str, deque[float]] = {}

    def _trim(self, key: str, now: float) -> deque[float]:
        q = self.hits.get(key)
        if q is None:
            if len(self.hits) >= _MAX_KEYS:
                self.hits.pop(next(iter(self.hits)))
            q = self.hits[key] = deque()
        while q and q[0] <= now - WINDOW:
            q.popleft()
        return q

    def wait(self, key: str, now: float) -> float:
        """Seconds until `key` may act again (0: it may now)."""
        q = self._trim(key, now)
        return 0.0 if len(q) < self.limit else q[0] + WINDOW - now

    def hit(self, key: str, now: float) -> float:
        q = self._trim(key, now)
        if len(q) >= self.limit:
            return q[0] + WINDOW - now
        q.append(now)
        return 0.0


class RateLimiter:
    def __init__(self, per_address: int, per_token: int, auth_failures: int) -> None:
        self._lock = threading.Lock()
        self._address = _Windows(per_address)
        self._token = _Windows(per_token)
        self._failures = _Windows(auth_failures)

    def check(self, address: str, token: str | None) -> int:
        """Steps 1-3; returns the Retry-After seconds, 0 when the request may go on."""
        now = time.monotonic()
        with self._lock:
            wait = self._failures.wait(address, now)
            if not wait:
                wait = self._address.hit(address, now)
            if not wait and token:
                wait = self._token.hit(hashlib.sha256(token.encode("utf-8", "replace")).hexdigest(), now)
        return max(1, math.ceil(wait)) if wait else 0

    def note_auth_failure(self, address: str) -> None:
        with self._lock:
            self._failures.hit(address, time.monotonic())
