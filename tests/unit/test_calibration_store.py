"""Calibration store: immutability, versions, explicit activation, crash safety."""

import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import pytest

from station.store.calibrations import CalibrationStore, CalibrationStoreError


def test_records_are_versioned_per_robot_and_activated(tmp_path):
    store = CalibrationStore(tmp_path / "cal.sqlite")
    a = store.add("posture", ["r1", "r2"], {"H_w_s": {"r1": [1, 2]}})
    b = store.add("posture", ["r1"], {"H_w_s": {"r1": [3, 4]}})
    assert a.versions == {"r1": 1, "r2": 1}
    assert b.versions == {"r1": 2}
    assert store.active("r1").id == b.id
    assert store.active("r2").id == a.id
    store.activate("r1", a.id, reason="roll back: r1 collided after calibration 2")
    assert store.active("r1").id == a.id
    assert [x[0] for x in store.activations("r1")] == [a.id, b.id, a.id]
    assert [r.id for r in store.history("r1")] == [b.id, a.id]
    assert store.active("r3") is None


def test_records_cannot_be_changed_or_deleted(tmp_path):
    store = CalibrationStore(tmp_path / "cal.sqlite")
    rec = store.add("kinematic", ["r1"], {"x": 1})
    conn = sqlite3.connect(tmp_path / "cal.sqlite")
    with pytest.raises(sqlite3.IntegrityError, match="immutable"):
        conn.execute("UPDATE calibrations SET record = '{}' WHERE id = ?", (rec.id,))
    with pytest.raises(sqlite3.IntegrityError, match="immutable"):
        conn.execute("DELETE FROM calibrations")


def test_activation_of_a_record_that_does_not_cover_the_robot_fails(tmp_path):
    store = CalibrationStore(tmp_path / "cal.sqlite")
    rec = store.add("posture", ["r1"], {})
    with pytest.raises(CalibrationStoreError, match="does not cover robot r2"):
        store.activate("r2", rec.id, "typo")
    with pytest.raises(CalibrationStoreError):
        store.add("posture", [], {})


def test_nan_is_refused_before_anything_is_written(tmp_path):
    store = CalibrationStore(tmp_path / "cal.sqlite")
    with pytest.raises(ValueError, match="not JSON compliant"):
        store.add("posture", ["r1"], {"rms": float("nan")})
    assert store.history() == []


WRITER = textwrap.dedent(
    """
    import sys
    from station.store.calibrations import CalibrationStore
    store = CalibrationStore(sys.argv[1])
    blob = [[float(i) for i in range(1000)] for _ in range(200)]  # ~1.5 MB per record
    print("ready", flush=True)
    i = 0
    while True:
        i += 1
        store.add("posture", ["r1", "r2"], {"n": i, "raw": blob})
    """
)


def test_killed_mid_write_leaves_only_complete_records(tmp_path):
    path = tmp_path / "cal.sqlite"
    env = dict(os.environ, PYTHONPATH=os.getcwd())
    for delay in (0.3, 0.55, 0.8):
        proc = subprocess.Popen(
            [sys.executable, "-c", WRITER, str(path)], env=env, stdout=subprocess.PIPE, text=True
        )
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        store = CalibrationStore(path)
        records = store.history(limit=10_000)  # every record is read and its checksum checked
        assert records, "the writer should have committed some records"
        versions = sorted(r.versions["r1"] for r in records)
        assert versions == list(range(1, len(records) + 1))
        assert store.active("r1").id == records[0].id
        assert all(len(r.record["raw"]) == 200 for r in records)
        store.close()


def test_a_sensor_calibration_is_activated_apart_from_the_global_one(tmp_path):
    store = CalibrationStore(tmp_path / "cal.sqlite")
    glob = store.add("posture", ["r1"], {"method": "posture"})
    sensor = store.add("sensor", ["r1"], {"method": "sensor"})
    assert store.active("r1").id == glob.id  # the sensor record did not replace it
    assert store.active_sensor("r1").id == sensor.id
    assert store.active_summaries()["r1"]["method"] == "posture"
    assert store.active_summaries(sensor=True)["r1"]["id"] == sensor.id
    newer = store.add("sensor", ["r1"], {"method": "sensor"})
    store.activate("r1", sensor.id, "back to the first sensor calibration")
    assert store.active_sensor("r1").id == sensor.id
    assert store.active("r1").id == glob.id
    assert store.active_sensor("r2") is None
    assert [a[0] for a in store.activations("r1")] == [glob.id, sensor.id, newer.id, sensor.id]
    store.close()


def test_status_warns_of_the_nominal_sensor_file_and_of_the_order():
    from station.api.models import CalibrationSummary
    from station.daemon.service import calibration_warnings

    def summary(cid: int, method: str) -> CalibrationSummary:
        return CalibrationSummary(
            id=cid, method=method, robots=["r"], version=1, created_utc="t", software_version="v"
        )

    warnings = calibration_warnings(
        {"r1": summary(1, "posture"), "r2": summary(4, "posture"), "r3": None},
        {"r1": summary(2, "sensor"), "r2": summary(3, "sensor"), "r3": None},
    )
    assert warnings == [
        "r1: global calibration 1 is older than sensor calibration 2; calibrate r1 globally "
        "again (order: sensor, then global)",
        "r3: no sensor calibration; the vision uses the nominal sensor file",
    ]
