"""The plant database: migrations, exactly-once writes, features, quarantine, views."""

from __future__ import annotations

import json
from datetime import UTC, datetime

import psycopg
import pytest

from station.api.keys import StationKeys
from station.plant.db import PlantDb, migrate, migrations
from station.plant.writer import Sample, Writer, to_batch
from tests.plant.conftest import wait_until
from tests.plant.test_records import FEATURE, RESULT

K = StationKeys("sim1")


def sample(key: str, payload: dict | bytes, source: str = "live") -> Sample:
    raw = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
    return Sample(key, raw, source, datetime.now(UTC))


def test_migrations_apply_once_and_refuse_a_changed_or_newer_history(dsn, tmp_path):
    db = PlantDb(dsn)
    assert db.migrate() == [m.version for m in migrations()]
    assert db.migrate() == []
    with db.conn.transaction():
        db.conn.execute("UPDATE schema_migrations SET sha256 = 'x' WHERE version = 2")
    with pytest.raises(Exception, match=r"migration 2 .* differs from 0002_views\.sql"):
        db.migrate()
    for m in migrations():
        (tmp_path / f"{m.version:04d}_{m.name}.sql").write_text(m.sql)
    with psycopg.connect(dsn) as conn:
        conn.execute(
            "UPDATE schema_migrations SET sha256 = %s WHERE version = 2", (migrations()[1].sha256,)
        )
        conn.execute("INSERT INTO schema_migrations VALUES (99, 'future', 'y')")
    with pytest.raises(Exception, match=r"the database has migrations \[99\]"):
        migrate(db.conn)
    n = len(migrations())
    (tmp_path / f"{n + 2:04d}_gap.sql").write_text("SELECT 1")
    with pytest.raises(Exception, match=rf"versions must be 1\.\.{n + 1}"):
        migrations(tmp_path)
    db.close()


def test_a_result_is_stored_once_with_its_features(dsn):
    db = PlantDb(dsn)
    db.migrate()
    live = sample(K.results("WSM1"), RESULT)
    again = sample(K.history("results", "WSM1/sim1-000012-WSM1"), RESULT, "backfill")
    first = db.store_batch(to_batch([live, again]))  # twice in one batch
    assert first.new_results == ["sim1-000012-WSM1"]
    assert first.duplicate_results == 1
    second = db.store_batch(to_batch([again]))
    assert second.new_results == []
    assert second.duplicate_results == 1
    with db.conn.transaction():
        row = db.conn.execute(
            "SELECT station_id, cycle, verdict, source, payload->>'extra_field_of_a_newer_station' "
            "FROM result"
        ).fetchall()
        assert row == [("sim1", 12, "OK", "live", "true")]
        feat = db.conn.execute(
            "SELECT feature, deviation_3d_mm, calibration_id FROM v_feature"
        ).fetchall()
    assert feat[0][0] == "F007"
    assert feat[0][1] == pytest.approx(2**0.5 * 0.1)
    assert feat[0][2] == 3
    (dev,) = db.deviations("sim1", "F007")
    assert dev["n_results"] == 1
    assert dev["mean_dn_mm"] == pytest.approx(0.05)
    db.close()


def test_the_writer_quarantines_what_the_database_refuses(dsn):
    """A NUL character passes JSON but not PostgreSQL text/jsonb: that sample alone goes to
    quarantine with the database's reason, the rest of its batch is stored."""
    writer = Writer(dsn)
    writer.start()
    bad = {**RESULT, "result_id": "r-bad", "features": [{**FEATURE, "reason": "a\u0000b"}]}
    good = {**RESULT, "result_id": "r-good"}
    writer.submit(sample(K.results("WSM1"), bad))
    writer.submit(sample(K.results("WSM1"), good))
    writer.submit(sample(K.results("WSM1"), b"{"))
    wait_until(lambda: writer.counters.received == 3 and writer.queue.empty(), "the batch")
    wait_until(lambda: writer.counters.stored + writer.counters.quarantined == 3, "the commit")
    writer.stop()
    with psycopg.connect(dsn) as conn:
        assert conn.execute("SELECT result_id FROM result").fetchall() == [("r-good",)]
        reasons = [r for (r,) in conn.execute("SELECT reason FROM quarantine ORDER BY id")]
    assert len(reasons) == 2
    assert any("the database refused it" in r for r in reasons)
    assert any("payload is not JSON" in r for r in reasons)


def test_a_full_queue_drops_and_asks_for_a_backfill_once_there_is_room(dsn):
    gaps: list[str] = []
    writer = Writer(dsn, queue_size=2, on_gap=lambda station, _cycle: gaps.append(station))
    results = [{**RESULT, "result_id": f"r{i}"} for i in range(3)]
    accepted = [writer.submit(sample(K.results("WSM1"), r)) for r in results]
    assert accepted == [True, True, False]
    assert writer.counters.dropped == 1
    assert gaps == []  # not while the queue is full
    writer.start()
    wait_until(lambda: gaps == ["sim1"], "the backfill request")
    writer.stop()
    assert writer.counters.stored == 2


def test_two_writers_store_each_result_once(dsn):
    """Two writer threads on their own connections take batches side by side; every result
    is queued twice (live and backfill), so they often hold the same ids at once."""
    writer = Writer(dsn, max_batch=7, writers=2)
    writer.start()
    results = [{**RESULT, "result_id": f"r{i:03d}"} for i in range(60)]
    for r in results:
        writer.submit(sample(K.results("WSM1"), r))
        writer.submit(sample(K.results("WSM1"), r, source="backfill"))
    wait_until(lambda: writer.counters.stored + writer.counters.duplicates == 120, "both copies")
    writer.stop()
    assert writer.counters.db_errors == 0
    assert (writer.counters.stored, writer.counters.duplicates) == (60, 60)
    with psycopg.connect(dsn) as conn:
        assert conn.execute(
            "SELECT count(*), count(DISTINCT result_id) FROM result"
        ).fetchone() == (60, 60)
        (features,) = conn.execute("SELECT count(*) FROM result_feature").fetchone()
    assert features == 60 * len(RESULT["features"])
