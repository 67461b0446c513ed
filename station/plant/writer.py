"""The collector's writer: samples queued on Zenoh threads, parsed and committed on one thread.

`submit` never blocks and never touches the database: it puts the raw sample on a bounded queue.
A full queue (the database slow or down) drops the sample, counts it and marks its station; once
a commit has gone through and the queue is below half full again, the writer hands each marked
station to `on_gap`, and the collector backfills it from its history; so does a station whose
committed results skip a cycle (`station.plant.gaps`: a result dropped on the bus before it
reached the collector), with the oldest cycle missing, so the backfill pages back that far. The
writer thread takes whatever is queued (up to `max_batch` samples), parses it
(`station.plant.records`; bad input goes to quarantine, logged) and commits it in one
transaction, so commits batch by themselves under load and a lone result is committed at once.
With `writers` > 1, that many threads do this side by side, each on its own connection (one
parses while another's transaction runs in PostgreSQL). A database that fails is retried with
the same batch, reconnecting, until it answers.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime

import psycopg

from station.plant.db import Batch, PlantDb, Quarantined, Stored, utc_now
from station.plant.gaps import CycleGaps
from station.plant.keys import station_of
from station.plant.records import BadInput, CalibrationRecord, ResultRecord, parse

log = logging.getLogger(__name__)
RETRY_S = (0.2, 0.5, 1.0, 2.0, 5.0)


@dataclass(frozen=True)
class Sample:
    key: str
    payload: bytes
    source: str  # 'live' or 'backfill'
    received_at: datetime


@dataclass
class Counters:
    received: int = 0
    stored: int = 0
    duplicates: int = 0
    calibrations: int = 0
    quarantined: int = 0
    dropped: int = 0
    batches: int = 0
    db_errors: int = 0


def deepest(a: int | None, b: int | None) -> int | None:
    """The older of two cycles to backfill down to (None: no bound known)."""
    return b if a is None else a if b is None else min(a, b)


def to_batch(samples: list[Sample]) -> Batch:
    """Parse the samples (pure): records and quarantine entries."""
    batch = Batch()
    for s in samples:
        try:
            record = parse(s.key, s.payload)
        except BadInput as exc:
            log.warning("quarantined (%s): %s", s.source, exc)
            batch.quarantine.append(
                Quarantined(s.key, s.payload, str(exc), s.received_at, station_of(s.key))
            )
            continue
        if isinstance(record, CalibrationRecord):
            batch.calibrations.append((record, s.source, s.received_at))
        else:
            batch.results.append((record, s.source, s.received_at))
    return batch


class Writer:
    """Queue + writer thread (see the module docstring)."""

    def __init__(
        self,
        dsn: str,
        max_batch: int = 500,
        queue_size: int = 10_000,
        on_gap: Callable[[str, int | None], None] | None = None,
        writers: int = 2,
    ) -> None:
        if writers < 1:
            raise ValueError(f"writers: at least 1, got {writers}")
        self.dsn = dsn
        self.max_batch = max_batch
        self.queue: queue.Queue[Sample] = queue.Queue(queue_size)
        self.on_gap = on_gap
        self.gaps: dict[str, int | None] = {}  # station -> oldest cycle missing, if known
        self.counters = Counters()
        self.cycle_gaps = CycleGaps()
        self._stop = threading.Event()
        self._lock = threading.Lock()  # counters, gaps and cycle_gaps
        self._take_lock = threading.Lock()  # one writer takes at a time: takes in queue order
        self._threads = [
            threading.Thread(target=self._run, name=f"plant-writer-{i}", daemon=True)
            for i in range(writers)
        ]

    def start(self) -> None:
        db = PlantDb(self.dsn)
        try:
            applied = db.migrate()
        finally:
            db.close()
        if applied:
            log.info("database migrated: versions %s applied", applied)
        for thread in self._threads:
            thread.start()

    def submit(self, sample: Sample) -> bool:
        """Queue a sample (any thread, never blocks); False if the queue was full."""
        try:
            self.queue.put_nowait(sample)
        except queue.Full:
            self.counters.dropped += 1
            station = station_of(sample.key)
            log.warning("writer queue full: %s dropped (backfill will fetch it)", sample.key)
            if station is not None:
                with self._lock:
                    self._mark(station, None)
            return False
        return True

    def stop(self, timeout_s: float = 30.0) -> None:
        """Commit what is queued, then stop the threads (each closes its connection)."""
        self._stop.set()
        for thread in self._threads:
            if thread.is_alive():
                thread.join(timeout_s)

    def _take(self) -> tuple[list[Sample], int]:
        """What is queued (up to max_batch) and its take number; ([], 0) after 0.2 s idle."""
        with self._take_lock:
            try:
                first = self.queue.get(timeout=0.2)
            except queue.Empty:
                return [], 0
            samples = [first]
            while len(samples) < self.max_batch:
                try:
                    samples.append(self.queue.get_nowait())
                except queue.Empty:
                    break
            with self._lock:
                self.counters.received += len(samples)
                return samples, self.cycle_gaps.take()

    def _run(self) -> None:
        db: list[PlantDb | None] = [None]  # this thread's connection, (re)opened by _commit
        try:
            while True:
                samples, take = self._take()
                if not samples:
                    if self._stop.is_set():
                        return
                    continue
                batch = to_batch(samples)
                stored = self._commit(db, batch)
                if stored is None:  # stopping while the database is down: backfilled later
                    return
                cycles = [(r.result.station, r.result.cycle) for r, _, _ in batch.results]
                self._count(stored, take, cycles)
        finally:
            if db[0] is not None:
                db[0].close()

    def _count(self, stored: Stored, take: int, cycles: list[tuple[str, int]]) -> None:
        with self._lock:
            skipped = self.cycle_gaps.committed(take, cycles)
            for station, cycle in skipped.items():
                log.warning("%s: cycle %d and maybe others missed on the bus", station, cycle)
                self._mark(station, cycle)
            c = self.counters
            c.batches += 1
            c.stored += len(stored.new_results)
            c.duplicates += stored.duplicate_results
            c.calibrations += stored.calibrations
            c.quarantined += stored.quarantined
            gaps: dict[str, int | None] = {}
            if self.gaps and self.queue.qsize() < self.queue.maxsize // 2:
                gaps, self.gaps = self.gaps, {}
        for station, down_to in sorted(gaps.items()):
            if self.on_gap is not None:
                self.on_gap(station, down_to)

    def _mark(self, station: str, cycle: int | None) -> None:
        """Backfill `station` (down to `cycle`, if given) once commits go through."""
        self.gaps[station] = deepest(self.gaps.get(station), cycle)

    def _commit(self, db: list[PlantDb | None], batch: Batch) -> Stored | None:
        attempt = 0
        while True:
            try:
                conn = db[0]
                if conn is None:
                    conn = db[0] = PlantDb(self.dsn)
                try:
                    return conn.store_batch(batch)
                except (psycopg.DataError, psycopg.IntegrityError, psycopg.ProgrammingError):
                    return self._one_by_one(conn, batch)
            except psycopg.Error as exc:
                with self._lock:
                    self.counters.db_errors += 1
                wait = RETRY_S[min(attempt, len(RETRY_S) - 1)]
                log.error("database write failed (%s); retrying in %.1f s", exc, wait)
                if db[0] is not None:
                    db[0].close()
                    db[0] = None
                if self._stop.wait(wait):
                    log.error("stopping with %d samples not written", len(batch))
                    return None
                attempt += 1

    def _one_by_one(self, db: PlantDb, batch: Batch) -> Stored:
        """A batch the database refused for its content: each item alone, and the ones it
        still refuses into quarantine with the database's reason."""
        new: list[str] = []
        dup = cal = quarantined = 0
        singles = [Batch(results=[r]) for r in batch.results]
        singles += [Batch(calibrations=[c]) for c in batch.calibrations]
        singles += [Batch(quarantine=[q]) for q in batch.quarantine]
        for single in singles:
            try:
                stored = db.store_batch(single)
            except (psycopg.DataError, psycopg.IntegrityError, psycopg.ProgrammingError) as exc:
                record = (single.results or single.calibrations)[0][0]
                reason = f"{record.key}: the database refused it: {exc}"
                log.warning("quarantined: %s", reason)
                payload = (
                    record.text.encode()
                    if isinstance(record, ResultRecord)
                    else json.dumps(record.payload).encode()
                )
                q = Quarantined(record.key, payload, reason, utc_now(), station_of(record.key))
                stored = db.store_batch(Batch(quarantine=[q]))
            new += stored.new_results
            dup += stored.duplicate_results
            cal += stored.calibrations
            quarantined += stored.quarantined
        return Stored(new, dup, cal, quarantined)
