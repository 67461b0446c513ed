"""ModbusRobotMotion against the sim robot controller over Modbus TCP on 127.0.0.1."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import time
from collections.abc import AsyncIterator

import numpy as np
import pytest

from drivers.base import LinkConfig
from drivers.errors import DeviceReportedError, DeviceTimeout, Disconnected, StaleData
from drivers.modbus_tcp import ModbusTcpConfig
from drivers.robot_motion import ModbusRobotMotion, RobotMotion, RobotMotionConfig, RobotState
from drivers.robot_motion.registers import ALARM_COLLISION
from sim_devices.sim_robot import MotionEvent, SimRobotConfig, SimRobotController

POSTURES = {1: (10.0, -20.0, 30.0, -40.0, 50.0, -60.0), 7: (0.0, 5.0, 0.0, 0.0, 90.0, 0.0)}


@pytest.fixture
def cell(fast_link: LinkConfig):
    """`async with cell(...) as (robot, motion, events)`; the link defaults to `fast_link`."""

    @contextlib.asynccontextmanager
    async def open_cell(
        robot_kw: dict | None = None, modbus_kw: dict | None = None, link: LinkConfig | None = None
    ) -> AsyncIterator[tuple[SimRobotController, ModbusRobotMotion, list[MotionEvent]]]:
        events: list[MotionEvent] = []
        config = SimRobotConfig(
            **({"postures_deg": POSTURES, "time_scale": 0.02, "seed": 5} | (robot_kw or {}))
        )
        robot = SimRobotController(config, on_motion=events.append)
        await robot.start()
        modbus = ModbusTcpConfig(
            port=robot.modbus_port, link=link or fast_link, **(modbus_kw or {})
        )
        motion = ModbusRobotMotion(RobotMotionConfig(modbus))
        try:
            await motion.connect()
            yield robot, motion, events
        finally:
            await motion.close()
            await robot.stop()

    return open_cell


def test_move_to_a_posture_and_world_hook(run, cell):
    async def scenario():
        async with cell() as (robot, motion, events):
            assert isinstance(motion, RobotMotion)
            status = await motion.read_status()
            assert status.state is RobotState.IDLE
            assert status.current_posture == 0
            started = await motion.start_move(7)
            assert started.state is RobotState.MOVING
            assert started.target_posture == 7
            status = await motion.wait_in_position(7, timeout_s=5.0)
            assert status.state is RobotState.IN_POSITION
            assert status.current_posture == 7
            assert [e.kind for e in events] == ["start", "arrived"]
            np.testing.assert_allclose(np.degrees(events[-1].q_rad), POSTURES[7], atol=0.005)
            np.testing.assert_allclose(robot.joints_rad(), events[-1].q_rad)
            await motion.move_to(1, timeout_s=5.0)
            assert motion.health().device_errors == 0

    run(scenario())


def test_untaught_posture_alarm_and_reset(run, cell):
    async def scenario():
        async with cell() as (_robot, motion, _events):
            with pytest.raises(DeviceReportedError) as info:
                await motion.start_move(99)
            assert info.value.code == "10"
            assert "not taught" in str(info.value)
            with pytest.raises(DeviceReportedError):
                await motion.start_move(1)  # refused while in alarm
            status = await motion.reset_alarm()
            assert status.state is RobotState.IDLE
            assert status.alarm_code == 0
            await motion.move_to(1, timeout_s=5.0)
            assert motion.health().device_errors == 2

    run(scenario())


def test_alarm_during_a_move_stops_it(run, cell):
    async def scenario():
        async with cell({"time_scale": 1.0}) as (robot, motion, events):
            await motion.start_move(1)
            robot.inject_alarm(ALARM_COLLISION)
            with pytest.raises(DeviceReportedError) as info:
                await motion.wait_in_position(1, timeout_s=2.0)
            assert info.value.code == str(ALARM_COLLISION)
            assert [e.kind for e in events] == ["start", "stopped"]
            assert np.all(np.abs(np.degrees(events[-1].q_rad)) < np.abs(POSTURES[1]))

    run(scenario())


def test_modbus_exception_replies_carry_their_code(run, cell):
    async def scenario():
        async with cell() as (_robot, motion, _events):
            with pytest.raises(DeviceReportedError) as info:
                await motion._write(10, [1], "write to the status block")
            assert info.value.code == "modbus-02"
            with pytest.raises(DeviceReportedError) as info:
                await motion._write(1, [7], "undefined command")
            assert info.value.code == "modbus-03"
            with pytest.raises(DeviceReportedError) as info:
                await motion._read(4, 2, "read the gap")
            assert info.value.code == "modbus-02"
            assert motion.health().device_errors == 3
            assert motion.connected
            await motion.move_to(1, timeout_s=5.0)

    run(scenario())


def test_silent_server_times_out_and_the_link_recovers(run, slow_backoff, cell):
    async def scenario():
        async with cell(link=slow_backoff) as (robot, motion, _events):
            robot.modbus.set_silent(True)
            t0 = time.monotonic()
            with pytest.raises(DeviceTimeout):
                await motion.read_status()
            assert time.monotonic() - t0 < 1.0
            with pytest.raises(Disconnected):
                await motion.read_status()  # the timeout dropped the connection
            robot.modbus.set_silent(False)
            await motion.wait_connected(3.0)
            await motion.move_to(1, timeout_s=5.0)
            health = motion.health()
            assert health.timeouts >= 1
            assert health.reconnects >= 1

    run(scenario())


def test_dropped_connections_and_server_restart_reconnect(run, wait_down, slow_backoff, cell):
    async def scenario():
        async with cell(link=slow_backoff) as (robot, motion, _events):
            robot.modbus.drop_connections()
            await wait_down(motion)
            with pytest.raises(Disconnected):
                await motion.read_status()
            await motion.wait_connected(3.0)
            await motion.read_status()
            await robot.modbus.stop()

            async def poll_status() -> None:
                for _ in range(50):
                    await motion.read_status()
                    await asyncio.sleep(0.01)

            with pytest.raises(Disconnected):
                await poll_status()
            await robot.modbus.start()
            await motion.wait_connected(3.0)
            await motion.move_to(7, timeout_s=5.0)
            assert motion.health().reconnects >= 2

    run(scenario())


def test_missing_station_heartbeat_raises_the_watchdog_alarm(run, cell):
    async def scenario():
        async with cell(
            {"time_scale": 1.0, "station_watchdog_s": 0.2}, {"heartbeat_period_s": 10.0}
        ) as (_robot, motion, events):
            await motion.start_move(1)
            with pytest.raises(DeviceReportedError) as info:
                await motion.wait_in_position(1, timeout_s=2.0)
            assert info.value.code == "20"
            assert events[-1].kind == "stopped"

    run(scenario())


def test_heartbeats_flow_both_ways(run, cell):
    async def scenario():
        async with cell(modbus_kw={"heartbeat_period_s": 0.02}) as (robot, motion, _events):
            first = (await motion.read_status()).controller_heartbeat
            await asyncio.sleep(0.2)
            assert (await motion.read_status()).controller_heartbeat != first
            assert robot.logic.station_hb is not None
            assert robot.logic.station_hb >= 3

    run(scenario())


def test_move_timeout_is_a_device_timeout(run, cell):
    async def scenario():
        async with cell({"time_scale": 1.0}) as (_robot, motion, _events):
            await motion.start_move(1)
            with pytest.raises(DeviceTimeout, match="not in position"):
                await motion.wait_in_position(1, timeout_s=0.1)

    run(scenario())


def test_frozen_controller_heartbeat_is_stale_data(run, cell):
    async def scenario():
        async with cell(modbus_kw={"peer_heartbeat_timeout_s": 0.1}) as (robot, motion, _e):
            await motion.read_status()
            robot.set_cycle_frozen(True)
            await motion.read_status()  # first sight of the frozen value
            await asyncio.sleep(0.15)
            with pytest.raises(StaleData, match="unchanged"):
                await motion.read_status()
            robot.set_cycle_frozen(False)
            await asyncio.sleep(0.05)
            await motion.read_status()
            assert motion.health().stale_data >= 1

    run(scenario())


def test_a_repeated_move_reads_less_status_and_a_faster_one_is_still_seen(run, cell):
    async def scenario():
        # moves of some 0.6 s: a poll every 20 ms the first time (the heartbeat's status reads,
        # every 0.2 s, are counted too)
        async with cell(robot_kw={"time_scale": 0.4}) as (robot, motion, _events):
            reads = []
            read_status = motion.read_status

            async def counted():
                reads.append(time.monotonic())
                return await read_status()

            motion.read_status = counted
            await motion.move_to(1, timeout_s=5.0)
            per_move = []
            for posture in (7, 1, 7, 1):
                n = len(reads)
                await motion.move_to(posture, timeout_s=5.0)
                per_move.append(len(reads) - n)
            # 7 and 1 the first time from 1 and 7: every period; then from the last duration
            assert min(per_move[:2]) >= 15, per_move
            assert 2 * max(per_move[2:]) <= min(per_move[:2]), per_move
            # the same move made twice as fast: seen in position all the same, once late
            robot.logic.config = dataclasses.replace(robot.logic.config, time_scale=0.2)
            status = await motion.move_to(7, timeout_s=5.0)
            assert status.current_posture == 7
            assert motion.health().timeouts == 0

    run(scenario())


def test_the_heartbeat_skips_its_status_read_when_another_read_checked_the_peer(run, cell):
    async def scenario():
        async with cell(modbus_kw={"heartbeat_period_s": 0.05}) as (robot, motion, _events):
            polls = []
            poll_peer = motion._poll_peer

            async def counted():
                polls.append(time.monotonic())
                await poll_peer()

            motion._poll_peer = counted
            beats = robot.logic.station_hb
            for _ in range(30):  # a move's polling: a status read every 10 ms for 0.3 s
                await motion.read_status()
                await asyncio.sleep(0.01)
            assert polls == []
            assert robot.logic.station_hb != beats  # the station heartbeat is still written
            await asyncio.sleep(0.3)  # nothing else reads: the heartbeat reads the status
            assert len(polls) >= 3, polls

    run(scenario())
