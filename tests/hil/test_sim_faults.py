"""The sim's fault controls the fault matrix uses (`sim_devices/station_sim.py`), each seen
by the station's real driver: serial garbage and an unplugged port, a CAN bus-off and a drive
fault, a frozen robot controller, Modbus exception codes, a silent PLC, bad camera headers."""

from __future__ import annotations

import asyncio

import pytest

from drivers.errors import DeviceReportedError, Disconnected, ProtocolError, StaleData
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


def test_frozen_controller_and_modbus_exceptions(sim_station):
    async def scenario():
        async with sim_station(["r1"]) as (cell, station):
            motion, plc = station.drivers.robots["r1"].motion, station.drivers.plc
            await motion.read_status()
            apply_control(cell, {"device": "robot.r1", "fault": "frozen", "on": True})
            frozen = await motion.read_status()  # answered, heartbeat not moving

            async def stale() -> None:
                while True:
                    status = await motion.read_status()  # raises StaleData once > 1 s frozen
                    assert status.controller_heartbeat == frozen.controller_heartbeat
                    await asyncio.sleep(0.1)

            with pytest.raises(StaleData, match=r"peer heartbeat \d+ unchanged"):
                await asyncio.wait_for(stale(), TIMEOUT_S)
            apply_control(cell, {"device": "robot.r1", "fault": "frozen", "on": False})

            async def moving() -> None:  # the heartbeat changes again: a status, no StaleData
                while True:
                    try:
                        await motion.read_status()
                        return
                    except StaleData:
                        await asyncio.sleep(0.05)

            await asyncio.wait_for(moving(), TIMEOUT_S)
            for device, client, code, name in (
                ("robot.r1", motion.read_status, 4, "SERVER DEVICE FAILURE"),
                ("plc", plc.read_line, 6, "SERVER DEVICE BUSY"),
            ):
                apply_control(cell, {"device": device, "fault": "modbus_exception", "on": code})
                with pytest.raises(DeviceReportedError, match=name) as exc:
                    await client()
                assert exc.value.code == f"modbus-{code:02d}"
                apply_control(cell, {"device": device, "fault": "modbus_exception", "on": 0})
                await client()

    asyncio.run(scenario())


def test_silent_plc_and_bad_camera_headers(sim_station):
    async def scenario():
        async with sim_station(["r1"]) as (cell, station):
            plc, camera = station.drivers.plc, station.drivers.robots["r1"].camera
            await plc.read_line()
            apply_control(cell, {"device": "plc", "fault": "modbus_silent", "on": True})
            await until("silent PLC dropped", lambda: not plc.connected)
            apply_control(cell, {"device": "plc", "fault": "modbus_silent", "on": False})
            await plc.wait_connected(TIMEOUT_S)
            await plc.read_line()
            await camera.capture(TIMEOUT_S)
            for bad, field in (
                ("magic", "magic"),
                ("version", "version"),
                ("length", "payload_len"),
            ):
                apply_control(cell, {"device": "camera.r1", "fault": "bad_header", "on": bad})
                with pytest.raises(Disconnected, match=f"out of sync: {field}"):  # no frame
                    await camera.capture(TIMEOUT_S)
                apply_control(cell, {"device": "camera.r1", "fault": "bad_header", "on": False})
                await camera.wait_connected(TIMEOUT_S)
                frame = await camera.capture(TIMEOUT_S)
                assert frame.image.size > 0

    asyncio.run(scenario())
