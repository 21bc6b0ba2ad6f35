"""The audit log: append-only and hash-chained (SECURITY.md 10 D11).

Every line records who did what (actor, action, package, version, digest, source address,
time, a small JSON detail). Line `n` carries `prev_hash` (line `n-1`'s hash, 64 zeros for the
first) and `hash = sha256(canonical JSON of every other field, prev_hash included)`; the
table `audit_head` holds the newest line's `seq` and hash, written in the same transaction.
`verify` walks the chain and reports, in this order:
1. a gap or repeat in `seq` (a line was deleted or inserted);
2. a line whose `prev_hash` is not the previous line's hash (a line was deleted or moved);
3. a line whose hash does not match its fields (a line was edited);
4. a head that does not name the last line (lines were deleted from the end).
An attacker who can write the database can rebuild the whole chain; `verify` prints the head
hash so an operator can anchor it elsewhere (a ticket, a second system) and compare later.

Appends serialise on `db.lock_audit` (PostgreSQL) or the SQLite write lock. A line is written
in the caller's transaction when there is one (publish, yank, ACL changes commit with their
line), else in a transaction of its own (refusals, which change nothing else). Secrets never
reach a line: tokens are named by their id, never by value.
"""

from __future__ import annotations

import hashlib
import json
import logging
from contextvars import ContextVar
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection

from registry import db

__all__ = ["append", "client_address", "verify"]

logger = logging.getLogger("registry")

GENESIS = "0" * 64
#: The source address of the request being served (set by the app's middleware).
client_address: ContextVar[str | None] = ContextVar("client_address", default=None)

_FIELDS = ("seq", "at", "actor", "action", "package", "version", "digest", "address", "detail", "prev_hash")


def _line_hash(row: dict[str, Any]) -> str:
    doc = {k: row[k] for k in _FIELDS}
    doc["seq"] = int(doc["seq"])
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
                          .encode("ascii")).hexdigest()


def append(conn: Connection, action: str, *, actor: str | None, package: str | None = None,
           version: str | None = None, digest: str | None = None, **detail: Any) -> int:
    """Add one line in `conn`'s transaction; returns its seq."""
    db.lock_audit(conn)
    head = conn.execute(sa.select(db.audit_head.c.seq, db.audit_head.c.hash).where(db.audit_head.c.id == 1)).first()
    seq = int(head.seq) + 1 if head is not None else 1
    prev = str(head.hash) if head is not None else GENESIS
    row = {"seq": seq, "at": db.utcnow(), "actor": actor, "action": action, "package": package,
           "version": version, "digest": f"sha256:{digest}" if digest and ":" not in digest else digest,
           "address": (client_address.get() or None), "prev_hash": prev,
           "detail": json.dumps({k: v for k, v in detail.items() if v is not None}, sort_keys=True,
                                separators=(",", ":"), default=str)[:4000]}
    row["hash"] = _line_hash(row)
    conn.execute(sa.insert(db.audit_log).values(**row))
    if head is None:
        conn.execute(sa.insert(db.audit_head).values(id=1, seq=seq, hash=row["hash"]))
    else:
        conn.execute(sa.update(db.audit_head).where(db.audit_head.c.id == 1).values(seq=seq, hash=row["hash"]))
    return seq


def append_alone(database: db.Database, action: str, **kw: Any) -> None:
    """`append` in a transaction of its own; a failure is logged, never raised (a refusal
    must still be answered)."""
    try:
        with database.write() as conn:
            append(conn, action, **kw)
    except Exception:
        logger.exception("could not write the audit line for %s", action)


def lines(conn: Connection, *, package: str | None = None, limit: int = 1000) -> list[dict[str, Any]]:
    a = db.audit_log
    q = sa.select(a).order_by(a.c.seq.desc()).limit(limit)
    if package is not None:
        q = q.where(a.c.package == package)
    return [_public(r._mapping) for r in conn.execute(q)][::-1]


def _public(r: Any) -> dict[str, Any]:
    return {"seq": int(r["seq"]), "at": r["at"], "actor": r["actor"], "action": r["action"], "package": r["package"],
            "version": r["version"], "digest": r["digest"], "address": r["address"],
            "detail": json.loads(r["detail"]), "hash": r["hash"]}


def verify(conn: Connection) -> dict[str, Any]:
    """Walk the chain (module docstring); returns {ok, lines, head, problems}."""
    a = db.audit_log
    problems: list[dict[str, Any]] = []
    prev = GENESIS
    expected = 1
    count = 0
    last_hash = GENESIS
    for r in conn.execute(sa.select(a).order_by(a.c.seq)):
        row = dict(r._mapping)
        seq = int(row["seq"])
        count += 1
        if seq != expected:
            problems.append({"seq": seq, "problem": "gap", "message": f"line {expected} is missing (next is {seq})"})
        if row["prev_hash"] != prev:
            problems.append({"seq": seq, "problem": "chain", "message": f"line {seq} does not follow the line "
                             "before it (a line was deleted, inserted or moved)"})
        if _line_hash(row) != row["hash"]:
            problems.append({"seq": seq, "problem": "edited", "message": f"line {seq} was edited: its hash does "
                             "not match its fields"})
        prev = str(row["hash"])
        last_hash = prev
        expected = seq + 1
    head = conn.execute(sa.select(db.audit_head.c.seq, db.audit_head.c.hash)).first()
    head_seq = int(head.seq) if head is not None else 0
    head_hash = str(head.hash) if head is not None else GENESIS
    if head_seq != expected - 1 or head_hash != last_hash:
        problems.append({"seq": head_seq, "problem": "truncated", "message": f"the head names line {head_seq}; "
                         f"the log ends at line {expected - 1} (lines were deleted from the end)"})
    return {"ok": not problems, "lines": count, "head": {"seq": head_seq, "hash": head_hash},
            "problems": problems[:100]}
