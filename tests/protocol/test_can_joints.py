"""CanJointReader against the sim robot controller over the real transports: python-can's
socketcand client against the sim socketcand server on 127.0.0.1, and the `virtual` bus."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass

import can
import numpy as np
import pytest

from drivers.base import LinkConfig
from drivers.can_joints import CanJointConfig, CanJointReader, JointReadout
from drivers.errors import (
    DeviceReportedError,
    DeviceTimeout,
    Disconnected,
    ProtocolError,
    StaleData,
)
from drivers.modbus_tcp import ModbusTcpConfig
from drivers.robot_motion import ModbusRobotMotion, RobotMotionConfig
from sim_devices.sim_robot import SimRobotConfig, SimRobotController, bus_sink, socketcand_sink
from sim_devices.socketcand_server import SocketcandServer

COUNTS_PER_DEG = (10000.0,) * 6
POSTURES = {1: (10.0, -20.0, 30.0, -40.0, 50.0, -60.0), 2: (0.0, 5.0, 0.0, 0.0, 90.0, 0.0)}
LINK = LinkConfig(timeout_s=0.5, connect_timeout_s=2.0, backoff_initial_s=0.05, backoff_max_s=0.2)
_virtual_channels = itertools.count()


def robot_config(**kw) -> SimRobotConfig:
    defaults = dict(postures_deg=POSTURES, counts_per_deg=COUNTS_PER_DEG, time_scale=0.02, seed=3)
    return SimRobotConfig(**(defaults | kw))


def reader_config(port: int, **kw) -> CanJointConfig:
    defaults = dict(
        interface="socketcand",
        channel="can0",
        bus_options={"host": "127.0.0.1", "port": port},
        counts_per_deg=COUNTS_PER_DEG,
        silence_timeout_s=0.3,
        link=LINK,
    )
    return CanJointConfig(**(defaults | kw))


@dataclass
class Cell:
    server: SocketcandServer
    robot: SimRobotController
    reader: CanJointReader


@contextlib.asynccontextmanager
async def socketcand_cell(**robot_kw) -> AsyncIterator[Cell]:
    server = SocketcandServer(channels=("can0",))
    await server.start()
    robot = SimRobotController(robot_config(**robot_kw), can_sink=socketcand_sink(server, "can0"))
    await robot.start()
    reader = CanJointReader(reader_config(server.port))
    try:
        await reader.connect()
        yield Cell(server, robot, reader)
    finally:
        await reader.close()
        await robot.stop()
        await server.stop()


async def wait_until(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.01)


def test_joint_vector_over_socketcand_follows_a_move(run):
    async def scenario():
        async with socketcand_cell() as cell:
            first = await cell.reader.next_joints(1.0)
            np.testing.assert_allclose(first.q_deg, 0.0, atol=1e-9)
            motion = ModbusRobotMotion(
                RobotMotionConfig(ModbusTcpConfig(port=cell.robot.modbus_port, link=LINK))
            )
            async with motion:
                await motion.move_to(1, timeout_s=5.0)
            vector = await cell.reader.next_joints(1.0)
            true_deg = np.degrees(cell.robot.joints_rad())
            np.testing.assert_allclose(vector.q_deg, true_deg, atol=0.5 / COUNTS_PER_DEG[0])
            np.testing.assert_allclose(vector.q_deg, POSTURES[1], atol=0.01)
            latest = cell.reader.read_joints(max_age_s=0.1)
            assert latest.t_received_mono_s >= vector.t_received_mono_s
            assert 0.0 <= vector.t_received_s - vector.t_sample_s < 0.5
            health = cell.reader.health()
            assert health.connected
            assert health.framing_errors == 0
            await wait_until(
                lambda: set(cell.reader.nmt_states()) == {1, 2, 3, 4, 5, 6}, 1.0, "heartbeats"
            )
            assert {state for state, _t in cell.reader.nmt_states().values()} == {0x05}

    run(scenario())


def test_virtual_bus_in_process(run):
    async def scenario():
        channel = f"test-virtual-{next(_virtual_channels)}"
        sender = can.Bus(interface="virtual", channel=channel)
        robot = SimRobotController(robot_config(initial_deg=(1, 2, 3, 4, 5, 6)), bus_sink(sender))
        await robot.start()
        reader = CanJointReader(
            CanJointConfig(interface="virtual", channel=channel, counts_per_deg=COUNTS_PER_DEG)
        )
        assert isinstance(reader, JointReadout)
        try:
            await reader.connect()
            vector = await reader.next_joints(1.0)
            np.testing.assert_allclose(vector.q_deg, [1, 2, 3, 4, 5, 6])
        finally:
            await reader.close()
            await robot.stop()
            sender.shutdown()

    run(scenario())


def test_can_silence_gives_stale_data_then_recovers_with_reconnect(run):
    async def scenario():
        async with socketcand_cell() as cell:
            await cell.reader.next_joints(1.0)
            cell.robot.set_can_silent(True)
            await asyncio.sleep(0.15)
            with pytest.raises(StaleData, match="ms old"):
                cell.reader.read_joints(max_age_s=0.1)
            with pytest.raises(DeviceTimeout, match="no joint vector within"):
                await cell.reader.next_joints(0.05)
            await wait_until(lambda: cell.reader.health().timeouts >= 2, 2.0, "silence timeout")
            cell.robot.set_can_silent(False)
            await wait_until(lambda: cell.reader.connected, 3.0, "reconnect")
            await cell.reader.next_joints(2.0)
            cell.reader.read_joints(max_age_s=0.5)
            health = cell.reader.health()
            assert health.stale_data >= 1
            assert health.reconnects >= 1

    run(scenario())


def test_dropped_tcp_connection_is_reopened(run):
    async def scenario():
        async with socketcand_cell() as cell:
            await cell.reader.next_joints(1.0)
            cell.server.drop_clients()
            await wait_until(lambda: cell.reader.health().reconnects >= 1, 3.0, "reconnect")
            await cell.reader.next_joints(1.0)
            assert cell.server.raw_clients == 1

    run(scenario())


def test_connect_fails_fast_without_server_and_on_a_bad_greeting(run):
    async def bad_greeter(reader, writer):
        writer.write(b"< hello >")
        await writer.drain()
        writer.close()

    async def scenario():
        probe = await asyncio.start_server(lambda r, w: w.close(), "127.0.0.1", 0)
        free_port = probe.sockets[0].getsockname()[1]
        probe.close()
        await probe.wait_closed()
        reader = CanJointReader(reader_config(free_port))
        t0 = time.monotonic()
        with pytest.raises(Disconnected):
            await reader.connect()
        assert time.monotonic() - t0 < 1.0
        with pytest.raises(Disconnected, match="no joint vector"):
            reader.read_joints()

        server = await asyncio.start_server(bad_greeter, "127.0.0.1", 0)
        reader = CanJointReader(reader_config(server.sockets[0].getsockname()[1]))
        with pytest.raises(ProtocolError, match="hello"):
            await reader.connect()
        assert reader.health().framing_errors == 1
        server.close()
        await server.wait_closed()

    run(scenario())


def test_drive_fault_is_a_device_error_with_the_emcy_code_until_reset(run):
    async def scenario():
        async with socketcand_cell() as cell:
            await cell.reader.next_joints(1.0)
            cell.robot.inject_drive_fault(3, 0x8611)
            await asyncio.sleep(0.05)
            with pytest.raises(DeviceReportedError) as info:
                await cell.reader.next_joints(1.0)
            assert info.value.code == "0x8611"
            assert cell.reader.active_emergencies() == {3: 0x8611}
            motion = ModbusRobotMotion(
                RobotMotionConfig(ModbusTcpConfig(port=cell.robot.modbus_port, link=LINK))
            )
            async with motion:
                await motion.reset_alarm()
            await asyncio.sleep(0.05)
            vector = await cell.reader.next_joints(1.0)
            assert vector.faulted_axes == ()
            assert cell.reader.active_emergencies() == {}
            assert cell.reader.health().device_errors >= 2

    run(scenario())


def test_malformed_and_error_frames_are_counted(run):
    async def scenario():
        async with socketcand_cell() as cell:
            await cell.reader.next_joints(1.0)
            cell.server.publish("can0", 0x181, b"\x01\x02")  # TPDO with DLC 2
            cell.server.publish("can0", 0x555, b"\x00")  # not ours
            cell.server.publish_error("can0", 0x004)
            await wait_until(
                lambda: cell.reader.health().extra["bus_error_frames"] == 1, 1.0, "error frame"
            )
            health = cell.reader.health()
            assert health.framing_errors == 1
            assert health.extra["foreign_frames"] == 1
            await cell.reader.next_joints(1.0)  # still working

    run(scenario())


def test_frames_sent_by_a_client_reach_the_bus(run):
    async def scenario():
        received = []
        server = SocketcandServer(on_frame=lambda *frame: received.append(frame))
        await server.start()
        listen = await asyncio.to_thread(
            can.Bus, interface="socketcand", channel="can0", host="127.0.0.1", port=server.port
        )
        talk = await asyncio.to_thread(
            can.Bus, interface="socketcand", channel="can0", host="127.0.0.1", port=server.port
        )
        try:
            await wait_until(lambda: server.raw_clients == 2, 1.0, "two raw clients")
            talk.send(
                can.Message(arbitration_id=0x601, data=[0x40, 0x41, 0x60, 0], is_extended_id=False)
            )
            msg = await asyncio.to_thread(listen.recv, 1.0)
            assert msg is not None
            assert msg.arbitration_id == 0x601
            assert bytes(msg.data) == b"\x40\x41\x60\x00"
            assert received == [("can0", 0x601, b"\x40\x41\x60\x00", False)]
        finally:
            listen.shutdown()
            talk.shutdown()
            await server.stop()

    run(scenario())


def test_channels_are_separate_buses(run):
    async def scenario():
        server = SocketcandServer(channels=("can0", "can1"))
        await server.start()
        buses = [
            await asyncio.to_thread(
                can.Bus, interface="socketcand", channel=ch, host="127.0.0.1", port=server.port
            )
            for ch in ("can0", "can1")
        ]
        try:
            await wait_until(lambda: server.raw_clients == 2, 1.0, "two raw clients")
            server.publish("can1", 0x181, b"\x01")
            msg = await asyncio.to_thread(buses[1].recv, 1.0)
            assert msg is not None
            assert msg.channel == "can1"
            assert bytes(msg.data) == b"\x01"
            assert await asyncio.to_thread(buses[0].recv, 0.1) is None
        finally:
            for bus in buses:
                bus.shutdown()
            await server.stop()

    run(scenario())


class GarblingBus:
    """A python-can bus whose `recv` raises as python-can's parsers do on a malformed message
    (every `every`-th call), around a real virtual bus."""

    def __init__(self, bus: can.BusABC, every: int) -> None:
        self.bus = bus
        self.every, self.calls, self.garbled = every, 0, 0

    def recv(self, timeout: float | None = None) -> can.Message | None:
        self.calls += 1
        if self.calls % self.every == 0:
            self.garbled += 1
            error = ValueError if self.garbled % 2 else IndexError
            raise error("malformed frame")
        return self.bus.recv(timeout)

    def shutdown(self) -> None:
        self.bus.shutdown()


def test_a_message_python_can_cannot_parse_is_counted_and_dropped_not_a_lost_link(run, monkeypatch):
    async def scenario():
        channel = f"test-virtual-{next(_virtual_channels)}"
        sender = can.Bus(interface="virtual", channel=channel)
        robot = SimRobotController(robot_config(initial_deg=(1, 2, 3, 4, 5, 6)), bus_sink(sender))
        await robot.start()
        buses: list[GarblingBus] = []
        real_bus = can.Bus

        def garbling_bus(**kw) -> GarblingBus:
            buses.append(GarblingBus(real_bus(**kw), 7))
            return buses[-1]

        monkeypatch.setattr(can, "Bus", garbling_bus)
        reader = CanJointReader(
            CanJointConfig(interface="virtual", channel=channel, counts_per_deg=COUNTS_PER_DEG)
        )
        try:
            await reader.connect()
            await wait_until(lambda: reader.health().framing_errors >= 4, 10.0, "garbled frames")
            vector = await reader.next_joints(1.0)  # still reading
            np.testing.assert_allclose(vector.q_deg, [1, 2, 3, 4, 5, 6])
            health = reader.health()
            assert health.connected
            assert health.reconnects == 0
            assert len(buses) == 1  # never reopened
            assert "malformed message dropped" in health.last_error
        finally:
            await reader.close()
            await robot.stop()
            sender.shutdown()

    run(scenario())


def test_repeated_tpdo_cycles_are_stale_not_fresh_joints(run):
    async def scenario():
        async with socketcand_cell() as cell:
            await cell.reader.next_joints(1.0)
            cell.robot.set_can_stale(True)  # the same sample again and again
            await wait_until(lambda: cell.reader.health().stale_data >= 3, 5.0, "repeats")
            with pytest.raises(DeviceTimeout, match="no joint vector within"):
                await cell.reader.next_joints(0.1)
            cell.robot.set_can_stale(False)
            await wait_until(lambda: cell.reader.connected, 5.0, "link back")
            await cell.reader.next_joints(2.0)

    run(scenario())
