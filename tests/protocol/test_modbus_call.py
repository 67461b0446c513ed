"""`ModbusTcpDevice._call` (drivers/modbus_tcp.py): cancellation and a lost link, no server."""

from __future__ import annotations

import asyncio

import pytest

from drivers.errors import Disconnected
from drivers.modbus_tcp import ModbusTcpConfig, ModbusTcpDevice


class Device(ModbusTcpDevice):
    station_heartbeat_address = 0

    async def _poll_peer(self) -> None:
        raise AssertionError("not polled here")


def opened() -> Device:
    device = Device("dev", ModbusTcpConfig())
    device._client = object()  # type: ignore[assignment]  # _call only hands it to `send`
    device._lost = asyncio.get_running_loop().create_future()
    return device


async def swallowing(_client: object) -> str:
    """A request whose reply and cancellation meet: Python 3.11's wait_for returns the reply."""
    try:
        await asyncio.sleep(10)
    except asyncio.CancelledError:
        return "late reply"
    return "reply"


def test_a_cancelled_caller_is_cancelled_even_when_the_request_swallows_it(run):
    async def scenario():
        call = asyncio.ensure_future(opened()._call("read", swallowing))
        await asyncio.sleep(0.01)
        call.cancel()
        with pytest.raises(asyncio.CancelledError):
            await call

    run(scenario())


def test_a_lost_link_fails_the_request_in_flight_at_once(run):
    async def scenario():
        device = opened()
        call = asyncio.ensure_future(device._call("read", lambda _c: asyncio.sleep(10)))
        await asyncio.sleep(0.01)
        assert device._lost is not None
        device._lost.set_result(None)
        with pytest.raises(Disconnected, match="read: connection lost"):
            await asyncio.wait_for(call, 1.0)
        with pytest.raises(Disconnected, match="not connected"):
            await device._call("read", swallowing)

    run(scenario())


def test_a_timeout_around_the_request_still_fires(run):
    async def scenario():
        with pytest.raises(TimeoutError):
            async with asyncio.timeout(0.05):
                await opened()._call("read", swallowing)

    run(scenario())
