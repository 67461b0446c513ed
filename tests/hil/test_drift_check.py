"""Drift checks on the simulated cell (`station.daemon.drift.DriftRun`) through the real robot,
joint and camera drivers: robot r1 measures its reference hole plate with a posture
calibration frozen from the world's truth at the artefact posture (a perfect method-1 pose at
calibration time). The first check is the reference; a base settled by 0.1 mm raises the alarm
after `consecutive` checks; the records survive a new monitor on the same file."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from station.assembly import RobotSetup
from station.daemon.drift import DriftRun
from station.daemon.sequencer import RunFailed
from station.quality.drift import DriftSettings
from station.quality.drift_monitor import DriftMonitor

ROBOT = "r1"
TIMEOUT_S = 240.0  # generous: a loaded machine
SETTINGS = DriftSettings(threshold_mm=0.06, consecutive=2)


async def _scenario(sim_station, tmp_path) -> None:
    async with sim_station([ROBOT]) as (cell, station):
        world = cell.world
        artefact = {a.robot: a for a in station.config.quality.drift.artefacts}[ROBOT]
        motion = station.drivers.robots[ROBOT].motion
        await motion.move_to(artefact.posture, 60.0)
        H_cal = world.H_w_s(ROBOT).copy()  # the calibration's pose of the artefact posture
        setup = RobotSetup(
            station.drivers.robots[ROBOT],
            station.sensors[ROBOT],
            lambda _posture, _q: H_cal,
            {"method": "posture", "id": 1},
        )
        monitor = DriftMonitor(tmp_path / "state", SETTINGS)
        seen: list[tuple[dict, bool]] = []

        def run(trigger: str) -> DriftRun:
            return DriftRun(
                f"drift-test-{len(seen)}",
                [ROBOT],
                {ROBOT: setup},
                {ROBOT: artefact},
                {ROBOT: station.features.for_robot(ROBOT)[0].posture},
                3,
                station.config.cycle,
                monitor,
                trigger,
                lambda check, alarm: seen.append((check, alarm)),
            )

        await run("calibration").run()
        ref = seen[-1][0]
        assert ref["kind"] == "reference"
        # the hole is where the plate's drawing says, within its as-built error and the
        # station's (here: none) calibration error
        assert np.linalg.norm(np.subtract(ref["centre_w_mm"], artefact.centre_w_mm)) < 1.0
        await run("command").run()
        quiet = seen[-1][0]
        assert quiet["kind"] == "check"
        assert quiet["drift_mm"] < SETTINGS.threshold_mm
        assert not seen[-1][1]
        world.settle_base(ROBOT, np.array([0.0, 0.0, -0.1]))
        await run("command").run()
        assert seen[-1][0]["beyond"]
        assert not seen[-1][1]  # one check beyond: not yet
        await run("schedule").run()
        check, alarm = seen[-1]
        assert alarm
        assert not check["ok"]
        assert 0.06 < check["drift_mm"] < 0.15
        # the sensor went down with the base, the station still takes it where it was: the
        # hole reads 0.1 mm high
        assert np.asarray(check["drift_w_mm"])[2] > 0.05
        again = DriftMonitor(tmp_path / "state", SETTINGS)
        assert again.last(ROBOT) == check
        # a new calibration: the next check is its reference
        setup.calibration = {"method": "posture", "id": 2}
        await run("calibration").run()
        assert seen[-1][0]["kind"] == "reference"
        # a robot without a calibration fails the run, naming it
        setup.poses = None
        with pytest.raises(RunFailed, match="r1: no active calibration"):
            await run("command").run()


def test_a_settled_base_raises_the_drift_alarm_through_the_drivers(sim_station, tmp_path):
    asyncio.run(asyncio.wait_for(_scenario(sim_station, tmp_path), TIMEOUT_S))
