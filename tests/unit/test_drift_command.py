"""`cmd/drift-check` at the daemon (in process, no devices): the payload, robots without an
artefact refused, a run without calibrations back in idle naming each robot, `status.drift`."""

from __future__ import annotations

import asyncio

import pytest

from station.api.codec import parse_command
from station.api.keys import StationKeys
from station.api.models import DriftCheckCommand, State


def test_the_payload_and_the_keys():
    assert parse_command("drift-check", b"{}") == DriftCheckCommand()
    assert parse_command("drift-check", b'{"robots": ["r1"]}') == DriftCheckCommand(robots=["r1"])
    with pytest.raises(ValueError, match=r"payload\.robots"):
        parse_command("drift-check", b'{"robots": "r1"}')
    keys = StationKeys("sim1")
    assert keys.drift_check == keys.command("drift-check")
    assert keys.drift_check.endswith("/cmd/drift-check")
    assert keys.drift_alarm("r2") == keys.alarm("drift", "r2")
    assert keys.topic_of(keys.drift_alarm("r2")) == "alarm"


def test_a_check_without_calibrations_ends_in_idle_naming_the_robots(offline_daemon):
    async def scenario() -> str:
        with pytest.raises(ValueError, match=r"robots: \['r9'\] have no reference artefact"):
            await offline_daemon.handle("drift-check", DriftCheckCommand(robots=["r9"]))
        reply = await offline_daemon.handle("drift-check", DriftCheckCommand(robots=["r1", "r3"]))
        assert reply.robots == ["r1", "r3"]
        assert offline_daemon.status().state == State.MEASURING
        assert offline_daemon.sequencer.task is not None
        await offline_daemon.sequencer.task
        return offline_daemon.status().reason

    reason = asyncio.run(scenario())
    assert offline_daemon.status().state == State.IDLE
    assert "r1: " in reason
    assert "r3: " in reason
    assert offline_daemon.status().drift == {"r1": None, "r2": None, "r3": None, "r4": None}


def test_status_text_shows_the_last_check_per_robot():
    from station.cli.render import status_text

    check = {
        "t": "2026-12-16T19:00:00.000Z",
        "kind": "check",
        "trigger": "schedule",
        "calibration": "posture#3",
        "drift_mm": 0.083,
        "u_mm": 0.006,
        "threshold_mm": 0.06,
        "beyond": True,
        "ok": False,
        "reference_t": "2026-12-16T07:00:00.000Z",
    }
    text = status_text({"state": "idle", "drift": {"r1": check, "r2": None}}, "sim1")
    assert "r1  check 2026-12-16T19:00:00.000Z  drift 0.083 ± 0.006 mm (beyond)" in text
    assert "threshold 0.06 mm  RECALIBRATE" in text
    assert "r2  no drift check yet" in text
