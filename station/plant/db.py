"""The plant's PostgreSQL store (psycopg 3): migrations, batched writes, plant queries.

Migrations are the ordered files `migrations/NNNN_name.sql` of this package; the table
`schema_migrations` records each applied version with the file's SHA-256, so a database that
was migrated by a different file of the same version, or by a newer collector, is refused.
`store_batch` writes one batch in one transaction: results keyed by `result_id` (`on conflict do
nothing`, so a re-delivered result is stored once) with their features in `result_feature`,
calibrations keyed by (station, robot, calibration id), and quarantined samples.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import psycopg
from psycopg.types.json import Jsonb

from station.plant.records import SCHEMA, CalibrationRecord, ResultRecord

MIGRATIONS_DIR = Path(__file__).with_name("migrations")
MIGRATION_FILE = re.compile(r"^(\d{4})_([a-z0-9_]+)\.sql$")
MIGRATION_LOCK = 0x504C414E  # pg_advisory_xact_lock key: one migrating collector at a time


class MigrationError(RuntimeError):
    """The database's schema history does not match this collector's migrations."""


@dataclass(frozen=True)
class Migration:
    version: int
    name: str
    sql: str

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.sql.encode()).hexdigest()


def migrations(folder: Path = MIGRATIONS_DIR) -> list[Migration]:
    """The migration files in version order; versions must run 1, 2, 3, ... without a gap."""
    found = []
    for path in sorted(folder.glob("*.sql")):
        m = MIGRATION_FILE.match(path.name)
        if m is None:
            raise MigrationError(f"{path.name}: migration files are named NNNN_name.sql")
        found.append(Migration(int(m.group(1)), m.group(2), path.read_text()))
    versions = [m.version for m in found]
    if versions != list(range(1, len(found) + 1)):
        raise MigrationError(f"migration versions must be 1..{len(found)}, found {versions}")
    return found


def migrate(conn: psycopg.Connection, folder: Path = MIGRATIONS_DIR) -> list[int]:
    """Apply the pending migrations in one transaction; returns the versions applied."""
    wanted = migrations(folder)
    with conn.transaction():
        conn.execute("SELECT pg_advisory_xact_lock(%s)", (MIGRATION_LOCK,))
        conn.execute(
            "CREATE TABLE IF NOT EXISTS schema_migrations (version integer PRIMARY KEY, "
            "name text NOT NULL, sha256 text NOT NULL, "
            "applied_at timestamptz NOT NULL DEFAULT now())"
        )
        applied: dict[int, str] = dict(
            conn.execute("SELECT version, sha256 FROM schema_migrations").fetchall()
        )
        newer = sorted(v for v in applied if v > len(wanted))
        if newer:
            raise MigrationError(
                f"the database has migrations {newer}; this collector knows 1..{len(wanted)}"
            )
        done = []
        for m in wanted:
            if m.version in applied:
                if applied[m.version] != m.sha256:
                    raise MigrationError(
                        f"migration {m.version} ({m.name}) in the database differs from "
                        f"{m.version:04d}_{m.name}.sql of this collector"
                    )
                continue
            conn.execute(m.sql)
            conn.execute(
                "INSERT INTO schema_migrations (version, name, sha256) VALUES (%s, %s, %s)",
                (m.version, m.name, m.sha256),
            )
            done.append(m.version)
    return done


@dataclass
class Quarantined:
    key: str
    payload: bytes
    reason: str
    received_at: datetime
    station: str | None = None


@dataclass
class Batch:
    """What one transaction writes; `source` per item is 'live' or 'backfill'."""

    results: list[tuple[ResultRecord, str, datetime]] = field(default_factory=list)
    calibrations: list[tuple[CalibrationRecord, str, datetime]] = field(default_factory=list)
    quarantine: list[Quarantined] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.results) + len(self.calibrations) + len(self.quarantine)


@dataclass(frozen=True)
class Stored:
    new_results: list[str]
    duplicate_results: int
    calibrations: int
    quarantined: int


RESULT_COLUMNS = (
    "result_id, station_id, cycle, body_id, body_seq, started, finished, verdict, "
    "schema_version, source, zenoh_key, received_at, payload"
)
# A batch of results is copied into a temporary table, then moved over in one statement that
# skips the result ids already stored and returns the new ones. The staging table compresses
# the payload as `result` does (lz4), so the move keeps the compressed value as it is. Rows go in
# result id order, so concurrent writers that share ids take their row locks in one order
# (one waits for the other instead of a deadlock).
STAGING = (
    "CREATE TEMP TABLE IF NOT EXISTS result_in "
    "(LIKE result INCLUDING DEFAULTS INCLUDING COMPRESSION) ON COMMIT DELETE ROWS"
)
MOVE_RESULTS = f"""
INSERT INTO result ({RESULT_COLUMNS}) SELECT {RESULT_COLUMNS} FROM result_in ORDER BY result_id
ON CONFLICT (result_id) DO NOTHING
RETURNING result_id
"""

FEATURE_COLUMNS = (
    "result_id, feature_id, name, kind, robot, posture, status, reason, measured_x_mm, "
    "measured_y_mm, measured_z_mm, nominal_x_mm, nominal_y_mm, nominal_z_mm, deviation_x_mm, "
    "deviation_y_mm, deviation_z_mm, deviation_normal_mm, diameter_mm, tolerance_mm, "
    "normal_tolerance_mm, calibration_method, calibration_id"
)

INSERT_CALIBRATION = """
INSERT INTO calibration (station_id, robot, calibration_id, method, created_utc, software_version,
                         source, first_seen, last_published, payload)
VALUES (%s, %s, %s, %s, %s, %s, %s, %s, %s, %s)
ON CONFLICT (station_id, robot, calibration_id)
DO UPDATE SET last_published = GREATEST(calibration.last_published, EXCLUDED.last_published)
"""

INSERT_QUARANTINE = """
INSERT INTO quarantine (received_at, zenoh_key, station_id, reason, payload)
VALUES (%s, %s, %s, %s, %s)
"""


def _xyz(v: list[float] | None) -> tuple[float | None, float | None, float | None]:
    return (None, None, None) if v is None else (v[0], v[1], v[2])


def _feature_rows(record: ResultRecord) -> list[tuple[Any, ...]]:
    rows = []
    for f in record.result.features:
        cal = f.calibration
        rows.append(
            (
                record.result.result_id,
                f.id,
                f.name,
                f.kind,
                f.robot,
                f.posture,
                f.status,
                f.reason,
                *_xyz(f.measured_w_mm),
                *_xyz(f.nominal_w_mm),
                *_xyz(f.deviation_w_mm),
                f.deviation_normal_mm,
                f.diameter_mm,
                f.tolerance_mm,
                f.normal_tolerance_mm,
                None if cal is None else cal.method,
                None if cal is None else cal.id,
            )
        )
    return rows


class PlantDb:
    """One connection to the plant database (not shared between threads)."""

    def __init__(self, dsn: str) -> None:
        self.conn = psycopg.connect(dsn, autocommit=False)

    def close(self) -> None:
        self.conn.close()

    def migrate(self) -> list[int]:
        return migrate(self.conn)

    def store_batch(self, batch: Batch) -> Stored:
        """Write the batch in one transaction (all of it or, on an error, none of it)."""
        new: list[str] = []
        seen: set[str] = set()
        results = []
        for item in batch.results:  # a result twice in one batch (live and backfill): once
            if item[0].result.result_id not in seen:
                seen.add(item[0].result.result_id)
                results.append(item)
        with self.conn.transaction(), self.conn.cursor() as cur:
            if results:
                cur.execute(STAGING)
                with cur.copy(f"COPY result_in ({RESULT_COLUMNS}) FROM STDIN") as copy:
                    for record, source, received in results:
                        r = record.result
                        copy.write_row(
                            (
                                r.result_id,
                                r.station,
                                r.cycle,
                                r.body_id,
                                r.body_seq,
                                r.started,
                                r.finished,
                                r.verdict,
                                SCHEMA,
                                source,
                                record.key,
                                received,
                                record.text,
                            )
                        )
                cur.execute(MOVE_RESULTS)
                new = [row[0] for row in cur.fetchall()]
                fresh = set(new)
                with cur.copy(f"COPY result_feature ({FEATURE_COLUMNS}) FROM STDIN") as copy:
                    for record, _, _ in results:
                        if record.result.result_id in fresh:
                            for row in _feature_rows(record):
                                copy.write_row(row)
            if batch.calibrations:
                cur.executemany(
                    INSERT_CALIBRATION,
                    [
                        (
                            c.station,
                            c.robot,
                            c.summary.id,
                            c.summary.method,
                            c.summary.created_utc,
                            c.summary.software_version,
                            source,
                            received,
                            received if source == "live" else None,
                            Jsonb(c.payload),
                        )
                        for c, source, received in batch.calibrations
                    ],
                )
            if batch.quarantine:
                cur.executemany(
                    INSERT_QUARANTINE,
                    [
                        (q.received_at, q.key, q.station, q.reason, q.payload)
                        for q in batch.quarantine
                    ],
                )
        return Stored(
            new, len(batch.results) - len(new), len(batch.calibrations), len(batch.quarantine)
        )

    # --- plant queries (read-only) ----------------------------------------------------------

    def results(
        self,
        station: str | None = None,
        body_id: str | None = None,
        result_id: str | None = None,
        since: datetime | None = None,
        limit: int = 100,
    ) -> list[tuple[str, str, str, dict[str, Any]]]:
        """(station, body_id, result_id, payload) newest first, filtered by what is given."""
        args: list[str | datetime]
        where, args = ["true"], []
        for column, value in (
            ("station_id", station),
            ("body_id", body_id),
            ("result_id", result_id),
        ):
            if value is not None:
                where.append(f"{column} = %s")
                args.append(value)
        if since is not None:
            where.append("finished >= %s")
            args.append(since)
        sql = (
            "SELECT station_id, body_id, result_id, payload FROM result WHERE "
            + " AND ".join(where)
            + " ORDER BY finished DESC NULLS LAST, stored_at DESC LIMIT %s"
        )
        with self.conn.transaction():
            return [tuple(r) for r in self.conn.execute(sql, [*args, limit]).fetchall()]

    def known_results(self, result_ids: list[str]) -> set[str]:
        """Which of these result ids are stored."""
        with self.conn.transaction():
            rows = self.conn.execute(
                "SELECT result_id FROM result WHERE result_id = ANY(%s)", (result_ids,)
            ).fetchall()
        return {r[0] for r in rows}

    def stations(self) -> list[dict[str, Any]]:
        """Per station: how many results, the last finished and stored times, quarantined."""
        sql = """
            SELECT s.station_id, count(r.result_id), max(r.finished), max(r.stored_at),
                   (SELECT count(*) FROM quarantine q WHERE q.station_id = s.station_id)
            FROM (SELECT station_id FROM result UNION SELECT station_id FROM quarantine
                  WHERE station_id IS NOT NULL) s
            LEFT JOIN result r USING (station_id)
            GROUP BY s.station_id ORDER BY s.station_id
        """
        with self.conn.transaction():
            rows = self.conn.execute(sql).fetchall()
        return [
            {
                "station": s,
                "results": n,
                "last_finished": None if f is None else f.isoformat(),
                "last_stored": None if t is None else t.isoformat(),
                "quarantined": q,
            }
            for s, n, f, t, q in rows
        ]

    def deviations(self, station: str | None, feature: str | None) -> list[dict[str, Any]]:
        """Rows of v_station_feature_deviation (mm), filtered by station and feature name."""
        where, args = ["true"], []
        for column, value in (("station_id", station), ("feature", feature)):
            if value is not None:
                where.append(f"{column} = %s")
                args.append(value)
        sql = (
            "SELECT * FROM v_station_feature_deviation WHERE "
            + " AND ".join(where)
            + " ORDER BY station_id, feature"
        )
        with self.conn.transaction(), self.conn.cursor() as cur:
            cur.execute(sql, args)
            names = [d.name for d in cur.description]  # type: ignore[union-attr]  # set by a SELECT
            return [
                {
                    n: (v.isoformat() if isinstance(v, datetime) else v)
                    for n, v in zip(names, row, strict=True)
                }
                for row in cur.fetchall()
            ]


def utc_now() -> datetime:
    return datetime.now(UTC)
