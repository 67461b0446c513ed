"""Modbus TCP device base (pymodbus client): register reads/writes with the house error model,
a station heartbeat writer and a watch on the peer's heartbeat register.

pymodbus' own reconnect is off (`reconnect_delay=0`); `drivers.base.DeviceDriver` reconnects
with backoff. A lost connection fails the request in flight at once with Disconnected; a request
timeout drops the connection too, so a late reply can never be taken for the next one.
"""

from __future__ import annotations

import abc
import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Self, TypeVar

from pymodbus.client import AsyncModbusTcpClient
from pymodbus.exceptions import ConnectionException, ModbusException
from pymodbus.pdu import ModbusPDU

from drivers.base import DeviceDriver, LinkConfig
from drivers.errors import (
    DeviceError,
    DeviceReportedError,
    DeviceTimeout,
    Disconnected,
    ProtocolError,
    StaleData,
)

T = TypeVar("T")
log = logging.getLogger(__name__)

MODBUS_EXCEPTIONS = {
    1: "ILLEGAL FUNCTION",
    2: "ILLEGAL DATA ADDRESS",
    3: "ILLEGAL DATA VALUE",
    4: "SERVER DEVICE FAILURE",
    5: "ACKNOWLEDGE",
    6: "SERVER DEVICE BUSY",
    8: "MEMORY PARITY ERROR",
    10: "GATEWAY PATH UNAVAILABLE",
    11: "GATEWAY TARGET DEVICE FAILED TO RESPOND",
}


@dataclass(frozen=True)
class ModbusTcpConfig:
    """host/port/device_id of the server (device_id is the MBAP unit identifier).

    heartbeat_period_s: how often the station heartbeat register is written (and the peer's
    status polled, unless another read saw it within the period); peer_heartbeat_timeout_s:
    the peer's heartbeat register must change within this time, else its status is StaleData.
    """

    host: str = "127.0.0.1"
    port: int = 502
    device_id: int = 1
    heartbeat_period_s: float = 0.2
    peer_heartbeat_timeout_s: float = 1.0
    link: LinkConfig = field(default_factory=LinkConfig)

    def __post_init__(self) -> None:
        if not self.host:
            raise ValueError("host: empty")
        if not 0 < self.port < 65536:
            raise ValueError(f"port: {self.port!r} outside 1..65535")
        if not 0 <= self.device_id <= 255:
            raise ValueError(f"device_id: {self.device_id!r} outside 0..255")
        for name in ("heartbeat_period_s", "peer_heartbeat_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)!r}")


def _discard(task: asyncio.Future[ModbusPDU]) -> None:
    """Retrieve the outcome of a request nobody waits for any more (no 'never retrieved')."""
    if not task.cancelled():
        task.exception()


class PeerHeartbeat:
    """Tracks when a peer's heartbeat register last changed (monotonic seconds)."""

    def __init__(self) -> None:
        self.value: int | None = None
        self.changed_mono_s = time.monotonic()
        self.observed_mono_s = -math.inf  # when the register was last read

    def reset(self) -> None:
        self.value = None
        self.changed_mono_s = time.monotonic()
        self.observed_mono_s = -math.inf

    def observe(self, value: int, now_mono_s: float | None = None) -> float:
        """Record a reading; returns the time since the value last changed."""
        now = time.monotonic() if now_mono_s is None else now_mono_s
        self.observed_mono_s = now
        if value != self.value:
            self.value = value
            self.changed_mono_s = now
        return now - self.changed_mono_s


class ModbusTcpDevice(DeviceDriver):
    """Base of the Modbus TCP drivers. Subclasses set `station_heartbeat_address` and
    implement `_poll_peer()` (read the status block that holds the peer heartbeat)."""

    station_heartbeat_address: int

    def __init__(self, name: str, config: ModbusTcpConfig) -> None:
        super().__init__(name, config.link)
        self.modbus = config
        self._client: AsyncModbusTcpClient | None = None
        # done when the connection of the moment is gone (None: no connection opened yet)
        self._lost: asyncio.Future[None] | None = None
        self._station_hb = 0
        self._peer = PeerHeartbeat()
        self._beat_task: asyncio.Task[None] | None = None

    @abc.abstractmethod
    async def _poll_peer(self) -> None:
        """Read the peer's status (and with it its heartbeat); called every heartbeat period."""

    # ---------------------------------------------------------------- lifecycle
    async def connect(self) -> None:
        await super().connect()
        if self._beat_task is None:
            self._beat_task = asyncio.get_running_loop().create_task(self._beat())

    async def close(self) -> None:
        if self._beat_task is not None:
            self._beat_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._beat_task
            self._beat_task = None
        await super().close()

    async def __aenter__(self) -> Self:
        await self.connect()
        return self

    async def __aexit__(self, *_exc: object) -> None:
        await self.close()

    async def _open(self) -> None:
        cfg = self.modbus
        self._lost = lost = asyncio.get_running_loop().create_future()

        def on_connect(up: bool) -> None:
            if not up and not lost.done():
                lost.set_result(None)
                self._link_lost("connection closed by the server")

        # pymodbus' own limit stays above ours, so that `link.timeout_s` (per request) and
        # `link.connect_timeout_s` (connect) are the ones that fire.
        client = AsyncModbusTcpClient(
            cfg.host,
            port=cfg.port,
            timeout=2.0 * max(self.link.timeout_s, self.link.connect_timeout_s),
            retries=0,
            reconnect_delay=0,
            trace_connect=on_connect,
        )
        self._client = client
        if not await client.connect():
            raise Disconnected(self.name, f"cannot connect to {cfg.host}:{cfg.port}")
        self._peer.reset()

    async def _close(self) -> None:
        client, self._client = self._client, None
        if self._lost is not None and not self._lost.done():
            self._lost.set_result(None)  # fail anything still waiting on the old connection
        if client is not None:
            client.close()

    # ---------------------------------------------------------------- requests
    async def _read(self, address: int, count: int, what: str) -> list[int]:
        async def op() -> list[int]:
            rr = await self._call(
                what,
                lambda c: c.read_holding_registers(
                    address, count=count, device_id=self.modbus.device_id
                ),
            )
            registers = list(rr.registers)
            if len(registers) != count:
                raise ProtocolError(self.name, f"{what}: {len(registers)} registers, asked {count}")
            return registers

        return await self._request(what, op)

    async def _write(self, address: int, values: list[int], what: str) -> None:
        async def op() -> None:
            await self._call(
                what, lambda c: c.write_registers(address, values, device_id=self.modbus.device_id)
            )

        await self._request(what, op)

    async def _request(self, what: str, op: Callable[[], Awaitable[T]]) -> T:
        try:
            return await self._exchange(what, op)
        except DeviceTimeout as exc:
            self._link_lost(f"{what}: timeout, dropping the connection ({exc})")
            raise

    async def _call(
        self, what: str, send: Callable[[AsyncModbusTcpClient], Awaitable[ModbusPDU]]
    ) -> ModbusPDU:
        """One pymodbus request; its reply or a mapped failure (Modbus exception -> code). A lost
        connection cancels the request in flight (Disconnected at once). The request runs
        shielded: our caller's cancellation (its timeout, close()) always reaches it here,
        even when pymodbus' `wait_for` (Python 3.11) swallows the one passed on to the
        request; one task and two callbacks per request, no watcher task."""
        client, lost = self._client, self._lost
        if client is None or lost is None or lost.done():
            raise Disconnected(self.name, f"{what}: not connected")
        call = asyncio.ensure_future(send(client))

        def cancel(_lost: asyncio.Future[None]) -> None:
            call.cancel()

        lost.add_done_callback(cancel)
        try:
            reply = await asyncio.shield(call)
        except asyncio.CancelledError:
            task = asyncio.current_task()
            if lost.done() and (task is None or not task.cancelling()):
                raise Disconnected(self.name, f"{what}: connection lost") from None
            raise  # our caller was cancelled (e.g. its timeout)
        except ConnectionException as exc:
            raise Disconnected(self.name, f"{what}: {exc}") from exc
        except ModbusException as exc:  # e.g. a reply with a wrong transaction or unit id
            raise ProtocolError(self.name, f"{what}: {exc}") from exc
        finally:
            lost.remove_done_callback(cancel)
            if not call.done():  # our caller was cancelled: drop the request, and its outcome
                call.cancel()
                call.add_done_callback(_discard)
        if reply.isError():
            code = int(getattr(reply, "exception_code", 0))
            name = MODBUS_EXCEPTIONS.get(code, "unknown exception")
            raise DeviceReportedError(self.name, f"modbus-{code:02d}", f"{what}: {name}")
        return reply

    def _check_peer_heartbeat(self, value: int, what: str) -> None:
        """Raise StaleData when the peer heartbeat register stopped changing."""
        frozen_s = self._peer.observe(value)
        limit_s = self.modbus.peer_heartbeat_timeout_s
        if frozen_s > limit_s:
            raise StaleData(
                self.name,
                f"{what}: peer heartbeat {value} unchanged for {frozen_s:.2f} s > {limit_s} s",
            )

    # ---------------------------------------------------------------- heartbeat
    async def _beat(self) -> None:
        """Write the heartbeat on a fixed schedule (every period from the start, not a period
        after the last exchange: the write and the poll's round trips do not add to the gap);
        one that fell more than a period behind starts over from now instead of bursting."""
        loop = asyncio.get_running_loop()
        period = self.modbus.heartbeat_period_s
        due = loop.time()
        while True:
            due += period
            if due < loop.time() - period:
                due = loop.time()
            await asyncio.sleep(max(0.0, due - loop.time()))
            if not self.connected:
                continue
            self._station_hb = (self._station_hb + 1) & 0xFFFF
            try:
                await self._write(self.station_heartbeat_address, [self._station_hb], "heartbeat")
                # the peer's heartbeat is checked by every status read: when another read (a
                # move's polling) checked it within the period, this one is not needed
                if time.monotonic() - self._peer.observed_mono_s >= period:
                    await self._poll_peer()
            except DeviceError as exc:
                log.debug("%s: heartbeat: %s", self.name, exc)
