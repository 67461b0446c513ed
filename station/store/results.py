"""Results store with an outbox: a result is committed before it is published.

`commit(result)` writes the result and its outbox entry in one transaction. A publisher takes
`pending()` entries, publishes them and marks them `published(id)`. A crash between commit and
publish leaves the entry pending, so it is published after the restart; a crash between publish
and mark publishes it again with the same stable result id, which subscribers use to drop the
repeat. The store itself never holds a result twice (the id is the primary key).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from station.clock import utc_now
from station.store.sqlite import open_store

SCHEMA = """
CREATE TABLE IF NOT EXISTS results (
    result_id TEXT PRIMARY KEY,
    body_id TEXT NOT NULL,
    created_utc TEXT NOT NULL,
    sha256 TEXT NOT NULL,
    payload TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS results_body ON results(body_id);
CREATE TABLE IF NOT EXISTS outbox (
    result_id TEXT PRIMARY KEY REFERENCES results(result_id),
    attempts INTEGER NOT NULL DEFAULT 0,
    last_error TEXT
);
CREATE TABLE IF NOT EXISTS counters (
    name TEXT PRIMARY KEY,
    value INTEGER NOT NULL
);
CREATE TRIGGER IF NOT EXISTS results_immutable_u BEFORE UPDATE ON results
BEGIN SELECT RAISE(ABORT, 'results are immutable'); END;
"""


class DuplicateResult(RuntimeError):
    """A result with this id is already stored."""


@dataclass(frozen=True)
class StoredResult:
    result_id: str
    body_id: str
    created_utc: str
    payload: dict[str, Any]


class ResultStore:
    """SQLite-backed results and their outbox (see the module docstring)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._conn = open_store(self.path, SCHEMA)

    def close(self) -> None:
        self._conn.close()

    def next_cycle(self) -> int:
        """A station-wide cycle number that never repeats, also across restarts."""
        c = self._conn
        c.execute("BEGIN IMMEDIATE")
        try:
            c.execute(
                "INSERT INTO counters VALUES ('cycle', 1) ON CONFLICT(name) DO UPDATE "
                "SET value = value + 1"
            )
            (value,) = c.execute("SELECT value FROM counters WHERE name = 'cycle'").fetchone()
            c.execute("COMMIT")
        except BaseException:
            c.execute("ROLLBACK")
            raise
        return int(value)

    def commit(self, result_id: str, body_id: str, payload: dict[str, Any]) -> StoredResult:
        """Store a complete result and queue it for publication, in one transaction."""
        text = json.dumps(payload, sort_keys=True, allow_nan=False)
        now = utc_now()
        c = self._conn
        c.execute("BEGIN IMMEDIATE")
        try:
            if c.execute("SELECT 1 FROM results WHERE result_id = ?", (result_id,)).fetchone():
                raise DuplicateResult(f"result {result_id} is already stored")
            c.execute(
                "INSERT INTO results VALUES (?, ?, ?, ?, ?)",
                (result_id, body_id, now, hashlib.sha256(text.encode()).hexdigest(), text),
            )
            c.execute("INSERT INTO outbox (result_id) VALUES (?)", (result_id,))
            c.execute("COMMIT")
        except BaseException:
            c.execute("ROLLBACK")
            raise
        return StoredResult(result_id, body_id, now, payload)

    def pending(self, limit: int = 100) -> list[StoredResult]:
        """Results not yet confirmed published, oldest first."""
        rows = self._conn.execute(
            "SELECT r.result_id, r.body_id, r.created_utc, r.payload FROM outbox o "
            "JOIN results r USING (result_id) ORDER BY r.rowid LIMIT ?",
            (limit,),
        ).fetchall()
        return [StoredResult(i, b, t, json.loads(p)) for i, b, t, p in rows]

    def published(self, result_id: str) -> None:
        """Mark a result as published (removes it from the outbox)."""
        self._conn.execute("DELETE FROM outbox WHERE result_id = ?", (result_id,))

    def requeue(self, result_id: str) -> None:
        """Put a published result back in the outbox (its publication may have been lost)."""
        self._conn.execute("INSERT OR IGNORE INTO outbox (result_id) VALUES (?)", (result_id,))

    def failed(self, result_id: str, error: str) -> None:
        """Count a failed publication attempt (the entry stays pending)."""
        self._conn.execute(
            "UPDATE outbox SET attempts = attempts + 1, last_error = ? WHERE result_id = ?",
            (error, result_id),
        )

    def get(self, result_id: str) -> StoredResult | None:
        row = self._conn.execute(
            "SELECT result_id, body_id, created_utc, payload FROM results WHERE result_id = ?",
            (result_id,),
        ).fetchone()
        return None if row is None else StoredResult(row[0], row[1], row[2], json.loads(row[3]))

    def history(
        self, body_id: str | None = None, limit: int = 100, before: str | None = None
    ) -> list[StoredResult]:
        """Newest first; only one body's results when `body_id` is given; with `before` (a
        stored result id) only the results stored before that one, so a reader pages back
        through the whole store. KeyError if `before` is not a stored result."""
        where, args = [], []
        if body_id is not None:
            where.append("body_id = ?")
            args.append(body_id)
        if before is not None:
            row = self._conn.execute(
                "SELECT rowid FROM results WHERE result_id = ?", (before,)
            ).fetchone()
            if row is None:
                raise KeyError(before)
            where.append("rowid < ?")
            args.append(row[0])
        rows = self._conn.execute(
            "SELECT result_id, body_id, created_utc, payload FROM results "
            + (f"WHERE {' AND '.join(where)} " if where else "")
            + "ORDER BY rowid DESC LIMIT ?",
            (*args, limit),
        ).fetchall()
        return [StoredResult(i, b, t, json.loads(p)) for i, b, t, p in rows]
