"""The sim's own zone check against the station's zone plan: the real motion drivers move the
four sim robots through config/zone_plan.toml with the cycle's guard (as
station/daemon/cycle.py's `measure_robot` takes and gives the zones), two bodies in a row; the
cell counts no two robots in one zone at once. Without the guard, two neighbours sent into their
shared zone together are counted (the check can fail)."""

from __future__ import annotations

import asyncio

import numpy as np

from drivers.modbus_tcp import ModbusTcpConfig
from drivers.robot_motion import ModbusRobotMotion, RobotMotionConfig
from sim_devices.cell import SimCell
from station.sequencer.guard import ZoneGuard, load_zone_plan
from tests.hil.conftest import CONFIG, WORLD

DEADLINE_S = 240.0  # the one scaled constant: generous for a loaded 2-core machine
TIME_SCALE = 0.01
DWELL_S = 0.005  # at each posture: the capture and vision of the cycle


async def _motions(cell: SimCell) -> dict[str, ModbusRobotMotion]:
    out = {}
    for name, devices in cell.endpoints()["robots"].items():
        m = devices["motion"]
        motion = ModbusRobotMotion(
            RobotMotionConfig(ModbusTcpConfig(host=m["host"], port=m["port"]), name=name)
        )
        await motion.connect()
        out[name] = motion
    return out


async def _robot(guard: ZoneGuard, motion: ModbusRobotMotion, postures: list[int]) -> None:
    """One robot's postures in order, the zones taken and given as the cycle does."""
    name = motion.name
    try:
        for posture in postures:
            await guard.before_move(name, posture)
            await motion.move_to(posture, DEADLINE_S)
            await asyncio.sleep(DWELL_S)
            guard.after_move(name, posture)
    finally:
        guard.give_all(name)


async def _guarded(tmp_path, bodies: int) -> tuple[int, int, list]:
    plan = load_zone_plan(CONFIG / "zone_plan.toml")
    cell = SimCell(WORLD, tmp_path / "run", time_scale=TIME_SCALE)
    await cell.start()
    motions = await _motions(cell)
    try:
        for _ in range(bodies):
            guard = plan.guard()
            await asyncio.gather(
                *(_robot(guard, motions[n], list(steps)) for n, steps in plan.steps.items())
            )
        watch = cell.zone_watch
        watch.check(asyncio.get_running_loop().time() + 1e9)  # every stay so far
        return watch.violations, watch.stays, watch.log
    finally:
        for motion in motions.values():
            await motion.close()
        await cell.stop()


def test_the_zone_plan_keeps_neighbours_apart_in_the_sim(tmp_path):
    violations, stays, log = asyncio.run(asyncio.wait_for(_guarded(tmp_path, 2), DEADLINE_S))
    assert stays >= 8  # both robots of both zones went in, twice: the check had work
    assert violations == 0, log


async def _unguarded(tmp_path) -> tuple[int, list]:
    cell = SimCell(WORLD, tmp_path / "run", time_scale=TIME_SCALE)
    await cell.start()
    motions = await _motions(cell)
    try:
        zone = next(z for z in cell.zone_watch.zones if z.name == "left_middle")
        inside = {}
        for name in zone.robots:  # a posture of each that lies in the zone (the sim's truth)
            postures = sorted(cell.programs[name])
            q = np.array([cell.programs[name][p] for p in postures])
            points = cell.world.flange_points_w_mm(name, q)
            inside[name] = next(p for p, x in zip(postures, points, strict=True) if zone.holds(x))
        await asyncio.gather(*(motions[n].move_to(p, DEADLINE_S) for n, p in inside.items()))
        cell.zone_watch.check(asyncio.get_running_loop().time() + 1e9)
        return cell.zone_watch.violations, cell.zone_watch.log
    finally:
        for motion in motions.values():
            await motion.close()
        await cell.stop()


def test_neighbours_in_their_zone_together_are_counted(tmp_path):
    violations, log = asyncio.run(asyncio.wait_for(_unguarded(tmp_path), DEADLINE_S))
    assert violations >= 1
    assert log[0]["zone"] == "left_middle"
    assert log[0]["robots"] == ["r1", "r2"]
