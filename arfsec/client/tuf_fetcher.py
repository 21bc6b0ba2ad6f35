"""An httpx `FetcherInterface` for `tuf.ngclient.Updater`: TUF metadata and targets over HTTP.

python-tuf does every TUF check itself (signatures, thresholds, versions, expiry, lengths and
hashes); what it leaves to the fetcher is the network (SECURITY.md 1.2, "slow retrieval" was
removed from TUF's goals because the spec cannot prevent it). This fetcher therefore:

1. never follows a redirect (a TUF URL answers itself or fails) and sends no credentials,
   with one exception: a private package's delegated role (`V.p-<hex>.json`) and its
   targets (`/_p/`) are served only to accounts that may see the package, so those two kinds
   of URL carry the session's token, and only when the URL's origin is the registry's own
   (`credentials`, set by `Session`); a token never reaches another host;
2. asks for identity encoding, so a length cap is a cap on bytes received, not on bytes
   after decompression (a gzip bomb would otherwise pass a 16 KiB timestamp cap);
3. has a connect and per-read timeout, plus an overall deadline for each file: the deadline is
   `tuf_fetch_deadline` plus the expected length at `registry_min_rate`, so a server dripping
   one byte per read timeout fails instead of hanging (10 F6);
4. stops reading at the cap python-tuf passes (`download_file`'s `max_length`) *and* refuses
   a `Content-Length` over it before reading any body (10 F5);
5. reports HTTP errors as `DownloadHTTPError` and timeouts as `SlowRetrievalError`, which the
   Updater wraps and `arfsec.client.trusted_index` maps to arfsec errors.

`requests` records every URL fetched (python-tuf's `fetch_tracker`), which the tests and the
partial-pull benchmark read.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import IO

import httpx
from tuf.api import exceptions
from tuf.ngclient.fetcher import FetcherInterface

from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = ["HttpxFetcher"]



def _private_url(url: str) -> bool:
    path = url.split("?", 1)[0]
    name = path.rsplit("/", 1)[-1]
    return "/_p/" in path or (name.endswith(".json") and ".p-" in name)


class HttpxFetcher(FetcherInterface):
    def __init__(self, *, limits: Limits = DEFAULT_LIMITS, client: httpx.Client | None = None,
                 user_agent: str = "arfsec") -> None:
        self._limits = limits
        self._own = client is None
        timeout = httpx.Timeout(limits.tuf_fetch_timeout)
        self._client = client or httpx.Client(timeout=timeout, follow_redirects=False, trust_env=False)
        self._headers = {"Accept-Encoding": "identity", "User-Agent": user_agent}
        self._max_length: int | None = None
        #: (origin URL prefix, headers): sent only with private-role URLs under that prefix
        self.credentials: tuple[str, dict[str, str]] | None = None
        self.requests: list[str] = []
        self.bytes_received = 0

    def close(self) -> None:
        if self._own:
            self._client.close()

    @contextmanager
    def download_file(self, url: str, max_length: int) -> Iterator[IO[bytes]]:
        # The cap is also needed inside `_fetch` (Content-Length check, deadline).
        self._max_length = max_length
        try:
            with super().download_file(url, max_length) as f:
                yield f
        finally:
            self._max_length = None

    def _fetch(self, url: str) -> Iterator[bytes]:
        cap = self._max_length
        deadline = time.monotonic() + self._limits.tuf_fetch_deadline + (cap or 0) / self._limits.registry_min_rate
        self.requests.append(url)
        headers = self._headers
        if self.credentials is not None and url.startswith(self.credentials[0]) and _private_url(url):
            headers = {**headers, **self.credentials[1]}
        request = self._client.build_request("GET", url, headers=headers)
        try:
            response = self._client.send(request, stream=True)
        except httpx.TimeoutException as e:
            raise exceptions.SlowRetrievalError(f"{url}: {e}") from None
        except httpx.HTTPError as e:
            raise exceptions.DownloadError(f"{url}: {e}") from None
        if response.status_code != 200:
            response.close()
            raise exceptions.DownloadHTTPError(f"{url}: HTTP {response.status_code}", response.status_code)
        if response.headers.get("content-encoding", "identity").lower() not in ("identity", ""):
            response.close()
            raise exceptions.DownloadError(f"{url}: encoded response ({response.headers['content-encoding']}) refused")
        declared = response.headers.get("content-length")
        if cap is not None and declared is not None and declared.isdigit() and int(declared) > cap:
            response.close()
            raise exceptions.DownloadLengthMismatchError(
                f"{url}: Content-Length {declared} exceeds the maximum allowed length of {cap}")
        return self._chunks(url, response, deadline)

    def _chunks(self, url: str, response: httpx.Response, deadline: float) -> Iterator[bytes]:
        try:
            for chunk in response.iter_raw():  # as received: a drip is seen per read
                if time.monotonic() > deadline:
                    raise exceptions.SlowRetrievalError(f"{url}: not received within the deadline")
                self.bytes_received += len(chunk)
                yield chunk
        except httpx.TimeoutException as e:
            raise exceptions.SlowRetrievalError(f"{url}: {e}") from None
        except httpx.HTTPError as e:
            raise exceptions.DownloadError(f"{url}: {e}") from None
        finally:
            response.close()
