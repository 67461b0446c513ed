"""The sim's fault controls the fault matrix uses (`sim_devices/station_sim.py`), each seen
by the station's real driver: serial garbage and an unplugged port, a CAN bus-off and a drive
fault."""

from __future__ import annotations

import asyncio

import pytest

from drivers.errors import ProtocolError
from sim_devices.station_sim import apply_control, set_unplugged

TIMEOUT_S = 60.0  # the one deadline: generous for a loaded 2-core machine


async def until(what: str, predicate) -> None:
    try:
        async with asyncio.timeout(TIMEOUT_S):
            while not predicate():  # noqa: ASYNC110 - polls driver health
                await asyncio.sleep(0.02)
    except TimeoutError:
        raise AssertionError(f"{what} not within {TIMEOUT_S} s") from None


def test_serial_garbage_and_unplugging(sim_station):
    async def scenario():
        async with sim_station(["r1"]) as (cell, station):
            tracker = station.drivers.tracker
            await tracker.status()
            apply_control(cell, {"device": "tracker", "fault": "garbage", "on": True})
            with pytest.raises(ProtocolError, match="corrupt reply"):  # never a wrong reading
                await tracker.status()
            apply_control(cell, {"device": "tracker", "fault": "garbage", "on": False})
            await set_unplugged(cell, {"device": "tracker", "fault": "unplugged", "on": True})
            await until("tracker gone", lambda: not tracker.connected)
            await set_unplugged(cell, {"device": "tracker", "fault": "unplugged", "on": False})
            await tracker.wait_connected(TIMEOUT_S)
            await tracker.status()

    asyncio.run(scenario())


def test_can_bus_off_and_drive_fault(sim_station):
    async def scenario():
        async with sim_station(["r1"]) as (cell, station):
            joints = station.drivers.robots["r1"].joints
            await joints.next_joints(5.0)
            apply_control(cell, {"device": "robot.r1", "fault": "can_bus_off", "on": True})
            await until("bus-off seen", lambda: joints.health().extra["bus_error_frames"] >= 1)
            await until("link lost", lambda: not joints.connected)
            apply_control(cell, {"device": "robot.r1", "fault": "can_bus_off", "on": False})
            await joints.wait_connected(TIMEOUT_S)
            await joints.next_joints(5.0)
            apply_control(cell, {"device": "robot.r1", "fault": "drive_fault", "on": 3})
            motion = station.drivers.robots["r1"].motion
            await until("alarm 30", lambda: motion.fault is not None and motion.fault[0] == 30)
            await motion.reset_alarm()
            await until("alarm cleared", lambda: motion.fault is None)

    asyncio.run(scenario())
