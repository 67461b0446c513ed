"""Latched device faults: a daemon started on a line PLC that latched a fault (after a crash
mid-body) reports it and holds FAULT until the line clears it; a robot alarm while idle is a
FAULT that `reset` clears with the controller's RESET. Real Modbus TCP to the sim line PLC and
robot controller, the daemon in process.

The crash is made as it happens: a PLC driver takes a body, goes BUSY and its process dies
(the heartbeat stops, the connection closes), the sim PLC latches fault 20.
"""

from __future__ import annotations

import asyncio
import socket

import pytest

from drivers.modbus_tcp import ModbusTcpConfig
from drivers.plc import ModbusLinePlc, PlcConfig, StationState
from drivers.robot_motion.registers import ALARM_COLLISION
from sim_devices.sim_plc import FAULT_STATION_HEARTBEAT_LOST, SimLinePlc, SimPlcConfig
from sim_devices.sim_robot import SimRobotConfig, SimRobotController
from station.api.models import EmptyCommand, MeasureCommand, State
from station.zenoh_session import open_session
from tests.offline_daemon import offline_daemon_in

BODIES = ("WVWZZZ1KZAW000001", "WVWZZZ1KZAW000002")
TIMEOUT_S = 60.0  # the one deadline: generous for a loaded 2-core machine
FAULT_CLAMP = 30


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def until(what: str, predicate) -> None:
    try:
        async with asyncio.timeout(TIMEOUT_S):
            while not predicate():  # noqa: ASYNC110 - polls state of the sim and the daemon
                await asyncio.sleep(0.02)
    except TimeoutError:
        raise AssertionError(f"{what} not within {TIMEOUT_S} s") from None


async def crash_mid_body(port: int) -> None:
    """A station that took a body and died while busy (no heartbeat, connection gone)."""
    dead = ModbusLinePlc(PlcConfig(ModbusTcpConfig(port=port)))
    await dead.connect()
    await dead.set_state(StationState.READY)
    await dead.wait_for_body(TIMEOUT_S)
    await dead.set_state(StationState.BUSY)
    await dead.close()


def test_a_latched_plc_fault_is_reported_at_start_and_after_a_reconnect(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_session("router", listen=[endpoint])

    async def scenario() -> None:
        sim = SimLinePlc(SimPlcConfig(bodies=BODIES, time_scale=0.01, station_watchdog_s=0.5))
        await sim.start()
        daemon = offline_daemon_in(tmp_path, [endpoint], plc_port=sim.port)
        try:
            await crash_mid_body(sim.port)
            await until("fault 20", lambda: sim.logic.fault_code == FAULT_STATION_HEARTBEAT_LOST)
            await daemon.start()
            # before any command: FAULT naming the PLC's fault, in state, reason and health
            status = daemon.status()
            assert status.state is State.FAULT, status
            assert "line_plc: device error 20: station heartbeat lost" in status.reason
            assert status.devices["line_plc"]["extra"]["plc_fault"]["code"] == 20
            with pytest.raises(ValueError, match=r"not accepted in state fault .*device error 20"):
                await daemon.handle("measure", MeasureCommand())
            with pytest.raises(ValueError, match="the fault persists: line_plc: device error 20"):
                await daemon.handle("reset", EmptyCommand())
            assert sim.logic.fault_code == FAULT_STATION_HEARTBEAT_LOST  # the station left it
            sim.inject_fault(0)  # the line clears its fault
            await until("PLC fault gone", lambda: daemon.drivers.plc.fault is None)
            await daemon.handle("reset", EmptyCommand())
            assert daemon.status().state is State.IDLE

            # a fault latched while the link was down is seen on the reconnect
            await sim.modbus.stop()
            await until("link lost", lambda: not daemon.drivers.plc.connected)
            sim.inject_fault(FAULT_CLAMP)
            await sim.modbus.start()
            await until("FAULT after the reconnect", lambda: daemon.status().state is State.FAULT)
            assert "device error 30: fixture clamp failure" in daemon.status().reason
            sim.inject_fault(0)
            await until("PLC fault gone", lambda: daemon.drivers.plc.fault is None)
            await daemon.handle("reset", EmptyCommand())

            # the body the dead station left is measured and its result reaches the PLC
            reply = await daemon.handle("measure", MeasureCommand())
            await until("cycle done", lambda: daemon.status().state is State.IDLE)
            assert f"cycle {reply.cycle} done" in daemon.status().reason, daemon.status()
            assert [body for body, _ in sim.logic.results] == [BODIES[0]]
        finally:
            await daemon.stop()
            await sim.stop()

    try:
        asyncio.run(scenario())
    finally:
        router.close()


def test_a_robot_alarm_while_idle_is_a_fault_that_reset_clears_with_the_controller_reset(
    tmp_path,
):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_session("router", listen=[endpoint])

    async def scenario() -> None:
        robot = SimRobotController(SimRobotConfig(postures_deg={1: (0.0,) * 6}, time_scale=0.01))
        await robot.start()
        daemon = offline_daemon_in(tmp_path, [endpoint], r1_motion_port=robot.modbus_port)
        try:
            await daemon.start()
            assert daemon.status().state is State.IDLE
            robot.inject_alarm(ALARM_COLLISION)
            await until("FAULT", lambda: daemon.status().state is State.FAULT)
            reason = daemon.status().reason
            assert f"motion_r1: device error {ALARM_COLLISION}" in reason, reason
            with pytest.raises(ValueError, match="not accepted in state fault"):
                await daemon.handle("measure", MeasureCommand())
            reply = await daemon.handle("reset", EmptyCommand())  # sends the controller RESET
            assert "motion_r1" in reply.cleared
            assert daemon.status().state is State.IDLE
            assert robot.logic.alarm_code == 0
        finally:
            await daemon.stop()
            await robot.stop()

    try:
        asyncio.run(scenario())
    finally:
        router.close()
