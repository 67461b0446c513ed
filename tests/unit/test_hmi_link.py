"""The HMI's station picture from `cmd/status` (station/hmi/link.py): what a status poll adds
and which page events it sends. No Zenoh session: the merge is pure."""

from __future__ import annotations

import threading

from station.hmi.link import StationLink

DRIFT_R1 = {
    "t": "2026-12-16T19:00:00.000Z",
    "kind": "check",
    "trigger": "schedule",
    "calibration": "posture 3",
    "drift_mm": 0.061,
    "u_mm": 0.008,
    "threshold_mm": 0.05,
    "beyond": True,
    "ok": False,
    "reference_t": "2026-12-16T17:00:00.000Z",
}


def offline_link() -> tuple[StationLink, list[tuple[str, object]]]:
    link = StationLink.__new__(StationLink)  # the merge needs only the picture and its lock
    link._lock = threading.Lock()
    link.picture = {
        "state": "idle",
        "devices": {},
        "calibrations": {},
        "sensor_calibrations": {},
        "warnings": [],
        "drift": {},
    }
    events: list[tuple[str, object]] = []
    link._emit = lambda kind, data: events.append((kind, data))  # type: ignore[method-assign]
    return link, events


def test_a_drift_check_in_the_status_reaches_the_page_once():
    link, events = offline_link()
    status = {"devices": {}, "calibrations": {}, "drift": {"r1": DRIFT_R1, "r2": None}}
    link._merge_status(status)
    assert link.picture["drift"] == {"r1": DRIFT_R1, "r2": None}
    assert events == [("drift", {"r1": DRIFT_R1, "r2": None})]
    link._merge_status(status)  # unchanged: no second event
    assert len(events) == 1


def test_a_status_without_drift_checks_is_an_empty_drift_picture():
    link, events = offline_link()
    link._merge_status({"devices": {}, "calibrations": {}})
    assert link.picture["drift"] == {}
    assert events == []


SENSOR_R1 = {
    "id": 4,
    "method": "sensor",
    "version": 1,
    "created_utc": "2026-12-16T18:00:00.000Z",
    "software_version": "0.1",
}


def test_sensor_calibrations_and_warnings_in_the_status_reach_the_page_once():
    link, events = offline_link()
    warning = "r1: the active global calibration is older than its sensor calibration"
    status = {
        "devices": {},
        "calibrations": {},
        "sensor_calibrations": {"r1": SENSOR_R1, "r2": None},
        "warnings": [warning],
    }
    link._merge_status(status)
    assert link.picture["sensor_calibrations"] == {"r1": SENSOR_R1, "r2": None}
    assert link.picture["warnings"] == [warning]
    assert events == [
        ("sensor_calibrations", {"r1": SENSOR_R1, "r2": None}),
        ("warnings", [warning]),
    ]
    link._merge_status(status)
    assert len(events) == 2
    link._merge_status({"devices": {}, "calibrations": {}})  # all cleared
    assert events[2:] == [("sensor_calibrations", {}), ("warnings", [])]
