"""CanJointReader's work on python-can's Notifier thread: receive errors, failing frames and the
hand-over of vectors to `next_joints` callers (in process, on python-can's `virtual` bus or a
bus that fails)."""

from __future__ import annotations

import asyncio
import itertools
import time

import can
import numpy as np
import pytest

from drivers.base import LinkConfig
from drivers.can_joints import CanJointConfig, CanJointReader
from drivers.can_joints.assembler import JointVector
from drivers.can_joints.codec import JointFrame, encode_tpdo
from drivers.errors import DeviceTimeout, Disconnected

COUNTS_PER_DEG = (10000.0,) * 6
_channels = itertools.count()


class FailingBus(can.BusABC):
    """A quiet bus whose every receive fails at once after `fail()` (an interface that went
    down); before that it opens fine."""

    def __init__(self) -> None:
        super().__init__(channel="failing")
        self.failing = False
        self.recv_calls = 0

    def fail(self) -> None:
        self.failing = True

    def _recv_internal(self, timeout: float | None) -> tuple[None, bool]:
        if not self.failing:
            time.sleep(timeout or 0.0)
            return None, False
        self.recv_calls += 1
        raise can.CanOperationError("interface down")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise can.CanOperationError("interface down")


def reader_on(channel: str, reconnect: bool = True) -> CanJointReader:
    return CanJointReader(
        CanJointConfig(
            interface="virtual",
            channel=channel,
            counts_per_deg=COUNTS_PER_DEG,
            link=LinkConfig(reconnect=reconnect, backoff_initial_s=5.0),
        )
    )


def send_cycle(bus: can.BusABC, cycle: int) -> None:
    for node in range(1, 7):
        can_id, data = encode_tpdo(JointFrame(node, 10000 * node, 0x0237, cycle, 8))
        bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))


def test_a_bus_failing_while_opening_fails_the_open(monkeypatch):
    async def scenario() -> None:
        bus = FailingBus()
        bus.fail()
        reader = reader_on("unused", reconnect=False)

        async def create_bus() -> can.BusABC:
            return bus

        monkeypatch.setattr(reader, "_create_bus", create_bus)
        try:
            await reader.connect()
        finally:
            await reader.close()

    with pytest.raises(Disconnected, match="lost while opening: bus receive failed"):
        asyncio.run(scenario())


def test_a_failing_bus_is_reported_once_and_the_thread_backs_off(monkeypatch):
    async def scenario() -> tuple[int, int, bool]:
        bus = FailingBus()
        reader = reader_on("unused", reconnect=False)

        async def create_bus() -> can.BusABC:
            return bus

        monkeypatch.setattr(reader, "_create_bus", create_bus)
        losses = []
        original = reader._link_lost
        monkeypatch.setattr(reader, "_link_lost", lambda r: (losses.append(r), original(r)))
        await reader.connect()
        bus.fail()
        await asyncio.sleep(0.5)
        calls = bus.recv_calls
        connected = reader.connected
        await reader.close()
        return len(losses), calls, connected

    losses, recv_calls, connected = asyncio.run(scenario())
    assert losses == 1
    assert recv_calls <= 10  # one at once, then one per RECEIVE_ERROR_PAUSE_S: no busy loop
    assert not connected


def test_a_frame_whose_handling_raises_is_dropped_and_counted(monkeypatch, caplog):
    async def scenario() -> tuple[CanJointReader, JointVector]:
        channel = f"test-threads-{next(_channels)}"
        sender = can.Bus(interface="virtual", channel=channel)
        reader = reader_on(channel)
        real = reader._on_tpdo
        calls = itertools.count()

        def flaky(msg: can.Message) -> None:
            if next(calls) == 0:
                raise ZeroDivisionError("a bug in frame handling")
            real(msg)

        monkeypatch.setattr(reader, "_on_tpdo", flaky)
        await reader.connect()
        try:
            send_cycle(sender, 1)  # its first frame is dropped: cycle 1 never completes
            send_cycle(sender, 2)
            vector = await reader.next_joints(2.0)
            return reader, vector
        finally:
            await reader.close()
            sender.shutdown()

    reader, vector = asyncio.run(scenario())
    assert vector.cycle == 2
    np.testing.assert_allclose(vector.q_deg, [1, 2, 3, 4, 5, 6])
    health = reader.health()
    assert health.protocol_errors == 1 and "a bug in frame handling" in health.last_error
    assert health.reconnects == 0
    assert "dropped" in caplog.text and "ZeroDivisionError" in caplog.text


def test_next_joints_gets_only_a_vector_completed_after_the_call():
    def vector(cycle: int, t_mono: float) -> JointVector:
        return JointVector(np.zeros(6), (0,) * 6, (0x0237,) * 6, cycle, 0.0, 0.0, t_mono)

    async def scenario() -> JointVector:
        reader = reader_on("unused")
        before = time.monotonic()
        waiting = asyncio.ensure_future(reader.next_joints(1.0))
        await asyncio.sleep(0)  # the waiter registers
        reader._deliver(vector(1, before))  # completed before the call
        await asyncio.sleep(0.01)
        assert not waiting.done()
        reader._deliver(vector(2, time.monotonic()))
        return await waiting

    assert asyncio.run(scenario()).cycle == 2


def test_next_joints_times_out_without_vectors():
    async def scenario() -> None:
        await reader_on("unused").next_joints(0.05)

    with pytest.raises(DeviceTimeout):
        asyncio.run(scenario())
