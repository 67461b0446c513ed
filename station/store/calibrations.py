"""Calibration store: immutable, versioned calibration records and the active one per robot.

A record is one successful calibration procedure: its method, the robots it covers, every raw
instrument measurement, the intermediate transforms, residuals, operator acknowledgements,
timestamps and the software version, as one JSON document. Records are never changed or deleted
(triggers refuse it). Each robot has at most one active global calibration (table `active`) and
at most one active sensor calibration (method "sensor", table `active_sensor`): a sensor record
never replaces the global one, nor the other way round. Switching either is an explicit act that
is itself logged (`activations`). A record is written in one transaction, so a crash leaves
either the old state or the new record complete, never a part of it.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from station import __version__
from station.clock import utc_now
from station.store.sqlite import open_store

SCHEMA = """
CREATE TABLE IF NOT EXISTS calibrations (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    method TEXT NOT NULL,
    robots TEXT NOT NULL,
    created_utc TEXT NOT NULL,
    software_version TEXT NOT NULL,
    sha256 TEXT NOT NULL,
    record TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS calibration_robots (
    calibration_id INTEGER NOT NULL REFERENCES calibrations(id),
    robot TEXT NOT NULL,
    version INTEGER NOT NULL,
    PRIMARY KEY (calibration_id, robot),
    UNIQUE (robot, version)
);
CREATE TABLE IF NOT EXISTS active (
    robot TEXT PRIMARY KEY,
    calibration_id INTEGER NOT NULL REFERENCES calibrations(id),
    since_utc TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS active_sensor (
    robot TEXT PRIMARY KEY,
    calibration_id INTEGER NOT NULL REFERENCES calibrations(id),
    since_utc TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS activations (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    robot TEXT NOT NULL,
    calibration_id INTEGER NOT NULL REFERENCES calibrations(id),
    at_utc TEXT NOT NULL,
    reason TEXT NOT NULL
);
CREATE TRIGGER IF NOT EXISTS calibrations_immutable_u BEFORE UPDATE ON calibrations
BEGIN SELECT RAISE(ABORT, 'calibration records are immutable'); END;
CREATE TRIGGER IF NOT EXISTS calibrations_immutable_d BEFORE DELETE ON calibrations
BEGIN SELECT RAISE(ABORT, 'calibration records are immutable'); END;
"""


SENSOR_METHODS = frozenset({"sensor"})
"""Methods that calibrate the sensor itself (activated in `active_sensor`)."""


def _active_table(method: str) -> str:
    return "active_sensor" if method in SENSOR_METHODS else "active"


class CalibrationStoreError(RuntimeError):
    """A store operation that cannot be done (unknown record, robot not covered, corrupt row)."""


@dataclass(frozen=True)
class CalibrationRecord:
    """One stored calibration; `versions` maps each robot to its calibration version number."""

    id: int
    method: str
    robots: tuple[str, ...]
    versions: dict[str, int]
    created_utc: str
    software_version: str
    record: dict[str, Any]

    def summary(self) -> dict[str, Any]:
        """The record without its raw data (for listings)."""
        return {
            "id": self.id,
            "method": self.method,
            "robots": list(self.robots),
            "versions": self.versions,
            "created_utc": self.created_utc,
            "software_version": self.software_version,
        }


class CalibrationStore:
    """SQLite-backed calibration records (see the module docstring)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._conn = open_store(self.path, SCHEMA)

    def close(self) -> None:
        self._conn.close()

    def add(
        self, method: str, robots: list[str], record: dict[str, Any], activate: bool = True
    ) -> CalibrationRecord:
        """Store a complete calibration (one transaction) and, by default, activate it."""
        if not robots:
            raise CalibrationStoreError("a calibration must cover at least one robot")
        text = json.dumps(record, sort_keys=True, allow_nan=False)
        digest = hashlib.sha256(text.encode()).hexdigest()
        now = utc_now()
        c = self._conn
        c.execute("BEGIN IMMEDIATE")
        try:
            cur = c.execute(
                "INSERT INTO calibrations (method, robots, created_utc, software_version, sha256,"
                " record) VALUES (?, ?, ?, ?, ?, ?)",
                (method, json.dumps(robots), now, __version__, digest, text),
            )
            cid = int(cur.lastrowid)  # type: ignore[arg-type]  # set by the INSERT above
            for robot in robots:
                (last,) = c.execute(
                    "SELECT COALESCE(MAX(version), 0) FROM calibration_robots WHERE robot = ?",
                    (robot,),
                ).fetchone()
                c.execute("INSERT INTO calibration_robots VALUES (?, ?, ?)", (cid, robot, last + 1))
                if activate:
                    self._activate(robot, cid, method, now, f"new calibration {cid}")
            c.execute("COMMIT")
        except BaseException:
            c.execute("ROLLBACK")
            raise
        return self.get(cid)

    def _activate(self, robot: str, cid: int, method: str, now: str, reason: str) -> None:
        self._conn.execute(
            f"INSERT INTO {_active_table(method)} VALUES (?, ?, ?) ON CONFLICT(robot) DO UPDATE "
            "SET calibration_id = excluded.calibration_id, since_utc = excluded.since_utc",
            (robot, cid, now),
        )
        self._conn.execute(
            "INSERT INTO activations (robot, calibration_id, at_utc, reason) VALUES (?, ?, ?, ?)",
            (robot, cid, now, reason),
        )

    def activate(self, robot: str, calibration_id: int, reason: str) -> None:
        """Make an existing calibration the active one of `robot` (an explicit, logged act):
        the active sensor calibration for method "sensor", else the active global one."""
        covered = self._conn.execute(
            "SELECT c.method FROM calibration_robots cr JOIN calibrations c ON c.id = "
            "cr.calibration_id WHERE cr.calibration_id = ? AND cr.robot = ?",
            (calibration_id, robot),
        ).fetchone()
        if covered is None:
            raise CalibrationStoreError(
                f"calibration {calibration_id} does not exist or does not cover robot {robot}"
            )
        self._conn.execute("BEGIN IMMEDIATE")
        try:
            self._activate(robot, calibration_id, covered[0], utc_now(), reason)
            self._conn.execute("COMMIT")
        except BaseException:
            self._conn.execute("ROLLBACK")
            raise

    def get(self, calibration_id: int) -> CalibrationRecord:
        row = self._conn.execute(
            "SELECT id, method, robots, created_utc, software_version, sha256, record "
            "FROM calibrations WHERE id = ?",
            (calibration_id,),
        ).fetchone()
        if row is None:
            raise CalibrationStoreError(f"no calibration {calibration_id}")
        return self._record(row)

    def _record(self, row: tuple[Any, ...]) -> CalibrationRecord:
        cid, method, robots, created, version, digest, text = row
        if hashlib.sha256(text.encode()).hexdigest() != digest:
            raise CalibrationStoreError(f"calibration {cid}: stored record fails its checksum")
        versions = dict(
            self._conn.execute(
                "SELECT robot, version FROM calibration_robots WHERE calibration_id = ?", (cid,)
            ).fetchall()
        )
        return CalibrationRecord(
            cid, method, tuple(json.loads(robots)), versions, created, version, json.loads(text)
        )

    def active_summaries(self, sensor: bool = False) -> dict[str, dict[str, Any]]:
        """Robot -> summary of its active global (or, `sensor`, sensor) calibration, without
        reading the records' data."""
        table = "active_sensor" if sensor else "active"
        rows = self._conn.execute(
            "SELECT a.robot, c.id, c.method, c.robots, c.created_utc, c.software_version, "
            f"cr.version FROM {table} a JOIN calibrations c ON c.id = a.calibration_id "
            "JOIN calibration_robots cr ON cr.calibration_id = c.id AND cr.robot = a.robot"
        ).fetchall()
        return {
            robot: {
                "id": cid,
                "method": method,
                "robots": json.loads(robots),
                "version": version,
                "created_utc": created,
                "software_version": sw,
            }
            for robot, cid, method, robots, created, sw, version in rows
        }

    def active(self, robot: str) -> CalibrationRecord | None:
        """The active global calibration of `robot`, or None."""
        row = self._conn.execute(
            "SELECT calibration_id FROM active WHERE robot = ?", (robot,)
        ).fetchone()
        return None if row is None else self.get(row[0])

    def active_sensor(self, robot: str) -> CalibrationRecord | None:
        """The active sensor calibration of `robot` (method "sensor"), or None."""
        row = self._conn.execute(
            "SELECT calibration_id FROM active_sensor WHERE robot = ?", (robot,)
        ).fetchone()
        return None if row is None else self.get(row[0])

    def history(self, robot: str | None = None, limit: int = 100) -> list[CalibrationRecord]:
        """Newest first; only those covering `robot` when given."""
        if robot is None:
            ids = self._conn.execute(
                "SELECT id FROM calibrations ORDER BY id DESC LIMIT ?", (limit,)
            ).fetchall()
        else:
            ids = self._conn.execute(
                "SELECT calibration_id FROM calibration_robots WHERE robot = ? "
                "ORDER BY calibration_id DESC LIMIT ?",
                (robot, limit),
            ).fetchall()
        return [self.get(i) for (i,) in ids]

    def activations(self, robot: str) -> list[tuple[int, str, str]]:
        """(calibration id, time, reason) of every switch of `robot`, oldest first."""
        return self._conn.execute(
            "SELECT calibration_id, at_utc, reason FROM activations WHERE robot = ? ORDER BY seq",
            (robot,),
        ).fetchall()
