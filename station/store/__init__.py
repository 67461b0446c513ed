"""Persistence on the station PC: SQLite in WAL mode, one file per store."""
