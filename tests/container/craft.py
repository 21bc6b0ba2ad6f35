"""Build zip archives byte by byte, every field overridable, for hostile-input tests.

Each hostile case in the tests is written out here in code (SECURITY.md section 11: crafted
archives generated in test code, not committed binaries). `Member` describes one entry;
`build` lays out local headers, data, optional data descriptors, the central directory and the
end records, with hooks to corrupt any of them.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field

LOCAL = struct.Struct("<IHHHHHIIIHH")
CENTRAL = struct.Struct("<IHHHHHHIIIHHHHHII")
EOCD = struct.Struct("<IHHHHIIH")
EOCD64 = struct.Struct("<IQHHIIQQQQ")
LOCATOR = struct.Struct("<IIQI")

UNIX = 3 << 8
FILE_MODE = 0o100644 << 16
DIR_MODE = (0o40755 << 16) | 0x10
UTF8 = 0x0800
DOS_DATE = 0x21  # 1980-01-01


def deflate(data: bytes, level: int = 9) -> bytes:
    co = zlib.compressobj(level, zlib.DEFLATED, -15)
    return co.compress(data) + co.flush()


def local_header(
    name: bytes,
    *,
    flags: int = UTF8,
    method: int = 0,
    crc: int = 0,
    csize: int = 0,
    size: int = 0,
    extra: bytes = b"",
    version: int = 20,
    signature: int = 0x04034B50,
) -> bytes:
    return (
        LOCAL.pack(signature, version, flags, method, 0, DOS_DATE, crc, csize, size, len(name), len(extra))
        + name
        + extra
    )


def central_header(
    name: bytes,
    *,
    offset: int,
    flags: int = UTF8,
    method: int = 0,
    crc: int = 0,
    csize: int = 0,
    size: int = 0,
    extra: bytes = b"",
    comment: bytes = b"",
    made_by: int = UNIX | 20,
    version: int = 20,
    disk: int = 0,
    external: int = FILE_MODE,
    signature: int = 0x02014B50,
) -> bytes:
    return (
        CENTRAL.pack(
            signature,
            made_by,
            version,
            flags,
            method,
            0,
            DOS_DATE,
            crc,
            csize,
            size,
            len(name),
            len(extra),
            len(comment),
            disk,
            0,
            external,
            offset,
        )
        + name
        + extra
        + comment
    )


def eocd(
    count: int,
    cd_size: int,
    cd_offset: int,
    *,
    disk: int = 0,
    cd_disk: int = 0,
    count_disk: int | None = None,
    comment: bytes = b"",
    comment_len: int | None = None,
) -> bytes:
    return (
        EOCD.pack(
            0x06054B50,
            disk,
            cd_disk,
            count if count_disk is None else count_disk,
            count,
            cd_size,
            cd_offset,
            len(comment) if comment_len is None else comment_len,
        )
        + comment
    )


def eocd64(
    count: int,
    cd_size: int,
    cd_offset: int,
    *,
    disk: int = 0,
    cd_disk: int = 0,
    count_disk: int | None = None,
    extensible: bytes = b"",
) -> bytes:
    return (
        EOCD64.pack(
            0x06064B50,
            44 + len(extensible),
            UNIX | 45,
            45,
            disk,
            cd_disk,
            count if count_disk is None else count_disk,
            count,
            cd_size,
            cd_offset,
        )
        + extensible
    )


def locator(eocd64_offset: int, *, disk: int = 0, total: int = 1) -> bytes:
    return LOCATOR.pack(0x07064B50, disk, eocd64_offset, total)


def extra_record(header_id: int, body: bytes) -> bytes:
    return struct.pack("<HH", header_id, len(body)) + body


def zip64_extra(*values: int) -> bytes:
    return extra_record(0x0001, b"".join(struct.pack("<Q", v) for v in values))


def unicode_path_extra(name: str, main_name: bytes) -> bytes:
    return extra_record(0x7075, b"\x01" + struct.pack("<I", zlib.crc32(main_name)) + name.encode("utf-8"))


def data_descriptor(crc: int, csize: int, size: int, *, signature: bool = True, zip64: bool = False) -> bytes:
    body = struct.pack("<IQQ" if zip64 else "<III", crc, csize, size)
    return (struct.pack("<I", 0x08074B50) if signature else b"") + body


@dataclass
class Member:
    """One entry. Unset local fields copy the central ones; `data` is the plain content."""

    name: str | bytes
    data: bytes = b""
    method: int = 0
    flags: int = UTF8
    payload: bytes | None = None  # bytes after the local header; default: data (deflated if 8)
    crc: int | None = None
    size: int | None = None
    csize: int | None = None
    made_by: int = UNIX | 20
    external: int = FILE_MODE
    cd_extra: bytes = b""
    comment: bytes = b""
    disk: int = 0
    offset: int | None = None  # central directory's local header offset override
    # local header only
    local: bool = True  # False: central record only (point `offset` at another's header)
    local_name: bytes | None = None
    local_method: int | None = None
    local_flags: int | None = None
    local_crc: int | None = None
    local_size: int | None = None
    local_csize: int | None = None
    local_extra: bytes = b""
    local_signature: int = 0x04034B50
    descriptor: bytes | None = None  # bytes written after the payload
    after: bytes = b""  # stray bytes written after this entry
    cd_signature: int = 0x02014B50
    _raw: bytes = field(default=b"", repr=False)

    def raw_name(self) -> bytes:
        return self.name.encode("utf-8") if isinstance(self.name, str) else self.name

    def stored_bytes(self) -> bytes:
        if self.payload is not None:
            return self.payload
        return deflate(self.data) if self.method == 8 else self.data


@dataclass
class Built:
    data: bytes
    offsets: list[int]
    cd_offset: int
    cd_size: int


def build_full(
    members: list[Member],
    *,
    prefix: bytes = b"",
    before_cd: bytes = b"",
    between_cd_and_end: bytes = b"",
    suffix: bytes = b"",
    count: int | None = None,
    cd_size: int | None = None,
    cd_offset: int | None = None,
    cd_bytes: bytes | None = None,
    zip64: bool = False,
    eocd_kwargs: dict[str, int] | None = None,
    eocd64_kwargs: dict[str, object] | None = None,
    locator_kwargs: dict[str, int] | None = None,
    saturate: bool = True,
    comment: bytes = b"",
) -> Built:
    out = bytearray(prefix)
    offsets: list[int] = []
    for m in members:
        name = m.raw_name()
        payload = m.stored_bytes()
        crc = zlib.crc32(m.data) if m.crc is None else m.crc
        size = len(m.data) if m.size is None else m.size
        csize = len(payload) if m.csize is None else m.csize
        offsets.append(len(out))
        if m.local:
            out += local_header(
                name if m.local_name is None else m.local_name,
                flags=m.flags if m.local_flags is None else m.local_flags,
                method=m.method if m.local_method is None else m.local_method,
                crc=crc if m.local_crc is None else m.local_crc,
                csize=csize if m.local_csize is None else m.local_csize,
                size=size if m.local_size is None else m.local_size,
                extra=m.local_extra,
                signature=m.local_signature,
            )
            out += payload
            if m.descriptor is not None:
                out += m.descriptor
        out += m.after
        m._raw = central_header(
            name,
            offset=offsets[-1] if m.offset is None else m.offset,
            flags=m.flags,
            method=m.method,
            crc=crc,
            csize=csize,
            size=size,
            extra=m.cd_extra,
            comment=m.comment,
            made_by=m.made_by,
            disk=m.disk,
            external=m.external,
            signature=m.cd_signature,
        )
    out += before_cd
    real_cd_offset = len(out)
    cd = b"".join(m._raw for m in members) if cd_bytes is None else cd_bytes
    out += cd
    out += between_cd_and_end
    n = len(members) if count is None else count
    size_ = len(cd) if cd_size is None else cd_size
    off = real_cd_offset if cd_offset is None else cd_offset
    if zip64:
        eocd64_pos = len(out)
        args64: dict[str, object] = {"count": n, "cd_size": size_, "cd_offset": off}
        args64.update(eocd64_kwargs or {})
        out += eocd64(**args64)  # type: ignore[arg-type]
        args_loc: dict[str, int] = {"eocd64_offset": eocd64_pos}
        args_loc.update(locator_kwargs or {})
        out += locator(**args_loc)
        if saturate:
            n, size_, off = 0xFFFF, 0xFFFFFFFF, 0xFFFFFFFF
    out += eocd(n, size_, off, comment=comment, **(eocd_kwargs or {}))
    out += suffix
    return Built(bytes(out), offsets, real_cd_offset, len(cd))


def build(members: list[Member], **kwargs: object) -> bytes:
    return build_full(members, **kwargs).data  # type: ignore[arg-type]


def fifield_overlap(n: int = 3, kernel_size: int = 1 << 20) -> bytes:
    """David Fifield's overlapping-file zip bomb ("A better zip bomb", 2019), n files.

    One DEFLATE kernel at the end is shared: each file's compressed data starts with a non-final
    stored block that quotes the next file's local header, then runs on into that file's data.
    Every file therefore decompresses the kernel, and n central directory records reuse it.
    """
    zeros = b"\0" * kernel_size
    kernel = deflate(zeros)
    headers: list[bytes] = [b""] * n
    compressed: list[bytes] = [b""] * n
    plain: list[bytes] = [b""] * n
    for i in reversed(range(n)):
        if i == n - 1:
            compressed[i], plain[i] = kernel, zeros
        else:
            nxt = headers[i + 1]
            quote = b"\x00" + struct.pack("<HH", len(nxt), len(nxt) ^ 0xFFFF)
            # the quoted bytes are header i+1, which is followed by file i+1's own data
            compressed[i] = quote + nxt + compressed[i + 1]
            plain[i] = nxt + plain[i + 1]
        headers[i] = local_header(
            f"f{i}".encode(),
            method=8,
            crc=zlib.crc32(plain[i]),
            csize=len(compressed[i]),
            size=len(plain[i]),
        )
    body = headers[0] + compressed[0]
    offsets = []
    pos = 0
    for i in range(n):
        offsets.append(pos)
        pos += len(headers[i]) + 5  # header, then the 5-byte stored-block quote
    cd = b"".join(
        central_header(
            f"f{i}".encode(),
            offset=offsets[i],
            method=8,
            crc=zlib.crc32(plain[i]),
            csize=len(compressed[i]),
            size=len(plain[i]),
        )
        for i in range(n)
    )
    return body + cd + eocd(n, len(cd), len(body))
