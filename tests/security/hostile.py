"""Attackers for the verified-handle tests: a Range server on 127.0.0.1 that switches to other
bytes after it has been read once, and evil twins of signed packages with forged CRCs."""

from __future__ import annotations

import re
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from arfsec.container import ZipReader
from tests.security.helpers import read_entries, write_entries


def evil_twin(signed: Path, out: Path, entry: str) -> Path:
    """`signed` with `entry`'s bytes changed but its length and CRC-32 forged to the original's
    (`tampered_same_crc`), everything else, the envelope included, as it was: the file differs
    from `signed` only inside that entry's data, which no CRC-checking reader can tell."""
    entries = read_entries(signed)
    data = entries[entry]
    start = _glb_bin_start(data) if data[:4] == b"glTF" else len(data) // 2 & ~3
    entries[entry] = tampered_same_crc(data, start)
    write_entries(out, entries)
    a, b = signed.read_bytes(), out.read_bytes()
    assert len(a) == len(b) and a != b
    span = entry_span(signed, entry)
    assert a[: span[0]] == b[: span[0]] and a[span[1] + 1 :] == b[span[1] + 1 :]
    return out


def _glb_bin_start(glb: bytes) -> int:
    json_len = int.from_bytes(glb[12:16], "little")
    return 12 + 8 + json_len + 8


def entry_span(path: Path, entry: str) -> tuple[int, int]:
    """[first, last] byte offsets of `entry`'s data in the file."""
    with ZipReader(path) as r:
        start = r.data_offset(entry)
        return start, start + r.info(entry).size - 1


@dataclass
class Site:
    """What the server serves: `good`, until `switch_after` requests touched `span`, then `evil`."""

    good: bytes = b""
    evil: bytes = b""
    span: tuple[int, int] = (0, -1)
    switch_after: int = 1
    etag: str = '"sha256:fixed"'  # a consistent liar: the entity tag never changes
    touched: int = 0
    requests: list[tuple[int, int]] = field(default_factory=list)
    # misbehaviour switches
    gzip: bool = False
    extra_body: int = 0
    etag_after: dict[int, str] = field(default_factory=dict)  # request number -> new ETag

    def body(self, a: int, b: int) -> bytes:
        overlaps = a <= self.span[1] and b >= self.span[0]
        source = self.good
        if overlaps:
            self.touched += 1
            if self.touched > self.switch_after:
                source = self.evil
        return source[a : b + 1]


def _handler(site: Site) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"

        def log_message(self, *args: object) -> None:
            pass

        def do_GET(self) -> None:
            m = re.fullmatch(r"bytes=(\d+)-(\d+)", self.headers.get("Range", ""))
            assert m is not None
            a, b = int(m.group(1)), min(int(m.group(2)), len(site.good) - 1)
            site.requests.append((a, b))
            body = site.body(a, b) + b"X" * site.extra_body
            etag = site.etag_after.get(len(site.requests), site.etag)
            self.send_response(206)
            self.send_header("Content-Range", f"bytes {a}-{b}/{len(site.good)}")
            self.send_header("Content-Length", str(len(body)))
            self.send_header("ETag", etag)
            if site.gzip:
                self.send_header("Content-Encoding", "gzip")
            self.end_headers()
            self.wfile.write(body)

    return Handler


@contextmanager
def serve(site: Site) -> Iterator[str]:
    server = ThreadingHTTPServer(("127.0.0.1", 0), _handler(site))
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/avatar.arf"
    finally:
        server.shutdown()
        server.server_close()


def forge_crc(data: bytes, target: int, bits: list[int]) -> bytes:
    """`data` with some of the given bit positions flipped so that its CRC-32 is `target`.

    CRC-32 is linear over GF(2): flipping bit k changes the CRC by a fixed vector for a fixed
    length, so 32 independent flips reach any CRC (a 32x32 linear system, solved here).
    """
    import zlib

    base = zlib.crc32(data)
    columns: list[tuple[int, int]] = []  # (crc change, which flips make it)
    for i, bit in enumerate(bits):
        flipped = bytearray(data)
        flipped[bit // 8] ^= 1 << (bit % 8)
        columns.append((zlib.crc32(bytes(flipped)) ^ base, 1 << i))
    basis: dict[int, tuple[int, int]] = {}  # pivot bit -> (vector, combination)
    for vec, combo in columns:
        for pivot in sorted(basis, reverse=True):
            if vec >> pivot & 1:
                vec ^= basis[pivot][0]
                combo ^= basis[pivot][1]
        if vec:
            basis[vec.bit_length() - 1] = (vec, combo)
    want, combo = base ^ target, 0
    for pivot in sorted(basis, reverse=True):
        if want >> pivot & 1:
            want ^= basis[pivot][0]
            combo ^= basis[pivot][1]
    if want:
        raise ValueError("these bit positions cannot reach the target CRC")
    out = bytearray(data)
    for i, bit in enumerate(bits):
        if combo >> i & 1:
            out[bit // 8] ^= 1 << (bit % 8)
    assert zlib.crc32(bytes(out)) == target
    return bytes(out)


def tampered_same_crc(data: bytes, start: int = 0) -> bytes:
    """Other bytes with the same length and CRC-32: low bits of 4-byte words from `start` flip
    (small changes to floats or indices), so a CRC-checking reader accepts them as the original."""
    import zlib

    changed = bytearray(data)
    changed[start] ^= 0x01
    bits = [(start + 4 * (k + 1)) * 8 for k in range(64)]
    forged = forge_crc(bytes(changed), zlib.crc32(data), bits)
    assert forged != data
    return forged
