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
    assert keys.drift_check == "station/sim1/cmd/drift-check"
    assert keys.drift_alarm("r2") == "station/sim1/alarm/drift/r2"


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
