"""Approach postures in the sim: through the station's motion drivers (config/station.toml,
`[motion] approach_postures = true`), every joint of the sim robot arrives at each measuring
posture from the same side whatever posture came before: the world's backlash flank
(`World.robot(name).approach`, one sign per joint) is one vector at every arrival, in the
program order, in a scrambled order and after the calibration and drift-check postures. Straight
moves (the driver without the approach) leave flanks that differ (the check can fail)."""

from __future__ import annotations

import asyncio

import numpy as np

from tests.hil.conftest import open_sim_station

DEADLINE_S = 240.0  # the one scaled constant: generous for a loaded 2-core machine
ROBOT = "r1"
OTHERS = [1000, 900, 1005, 2050, 1105]  # calibration, drift, sweeps, campaign in between


def _visits(measuring: list[int]) -> list[int]:
    """Measuring postures in program order, reversed, and interleaved with other postures."""
    rng = np.random.default_rng(14)
    scrambled = list(rng.permutation(measuring))
    mixed = [p for pair in zip(scrambled, OTHERS * 4, strict=False) for p in pair]
    return measuring + measuring[::-1] + mixed


async def _flanks(tmp_path, approach: bool) -> tuple[list[int], list[np.ndarray]]:
    async with open_sim_station(tmp_path, [ROBOT], sensor_units=False) as (cell, station):
        motion = station.drivers.robots[ROBOT].motion
        if not approach:
            motion = motion.motion  # type: ignore[attr-defined]  # the driver the wrapper plays
        measuring = sorted(f.posture for f in station.features.for_robot(ROBOT))
        arrivals, flanks = [], []
        for posture in _visits(measuring):
            await motion.move_to(int(posture), DEADLINE_S)
            if posture in measuring:
                arrivals.append(int(posture))
                flanks.append(cell.world.robot(ROBOT).approach.copy())
        return arrivals, flanks


def test_every_joint_arrives_at_each_measuring_posture_from_one_side(tmp_path):
    arrivals, flanks = asyncio.run(asyncio.wait_for(_flanks(tmp_path, True), DEADLINE_S))
    assert len(arrivals) > 30
    assert all(np.array_equal(f, flanks[0]) for f in flanks), (arrivals, flanks)


def test_straight_moves_leave_the_flanks_to_the_path(tmp_path):
    arrivals, flanks = asyncio.run(asyncio.wait_for(_flanks(tmp_path, False), DEADLINE_S))
    assert len(arrivals) > 30
    assert len({tuple(f) for f in flanks}) > 1
