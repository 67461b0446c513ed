"""Opening a SQLite store the same way everywhere: WAL journal, full sync, foreign keys."""

from __future__ import annotations

import sqlite3
from pathlib import Path


def open_store(path: str | Path, schema: str) -> sqlite3.Connection:
    """Open (or create) a store and apply its schema (idempotent DDL).

    WAL lets readers (history queries) run while the daemon writes; synchronous=FULL makes a
    committed transaction survive a power cut, not only a process crash.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    conn = sqlite3.connect(path, isolation_level=None, check_same_thread=False, timeout=10.0)
    conn.execute("PRAGMA journal_mode=WAL")
    conn.execute("PRAGMA synchronous=FULL")
    conn.execute("PRAGMA foreign_keys=ON")
    conn.executescript(schema)
    return conn
