"""A pymodbus TCP server around one `SimDevice`, with the faults the sims need.

Uses the pymodbus 3.16 `SimDevice`/`SimData` datastore: `ModbusDeviceContext` and friends log a
deprecation warning and are converted to a SimDevice by the server anyway (and
`async_setValues` on the `ModbusServerContext` one built answers DEVICE_BUSY; only
`server.context` reaches the registers). Register contents are owned by the device logic: its
`action` coroutine runs on every request, refreshes the registers in place and may refuse a
request with a Modbus exception code; registers marked read-only refuse client writes (02).
Faults: `set_silent` (requests held unanswered), `drop_connections`, `set_exception` (every
request refused with one exception code, as a controller whose Modbus gateway reports a
failure or is busy).
"""

from __future__ import annotations

import asyncio
import logging

from pymodbus.constants import ExcCodes
from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import SimAction, SimData, SimDevice

log = logging.getLogger(__name__)


class ModbusSimServer:
    """Serves `simdata` as device `device_id` on host:port (port 0: a free one)."""

    def __init__(
        self,
        name: str,
        simdata: list[SimData],
        action: SimAction,
        device_id: int = 1,
        host: str = "127.0.0.1",
        port: int = 0,
    ) -> None:
        self.name = name
        self.host = host
        self._port = port
        self._simdata = simdata
        self._device_id = device_id
        self._user_action = action
        self._answering = asyncio.Event()
        self._answering.set()
        self._server: ModbusTcpServer | None = None
        self._exception: ExcCodes | None = None
        self.requests = 0

    @property
    def port(self) -> int:
        if self._server is None or self._server.transport is None:
            raise RuntimeError(f"{self.name}: Modbus server not started")
        return int(self._server.transport.sockets[0].getsockname()[1])

    async def start(self) -> None:
        """Listen (again after stop(): on the same port)."""
        device = SimDevice(self._device_id, simdata=self._simdata, action=self._action)
        self._server = ModbusTcpServer(device, address=(self.host, self._port))
        await self._server.serve_forever(background=True)
        self._port = self.port
        log.info("%s: Modbus TCP on %s:%d", self.name, self.host, self._port)

    async def stop(self) -> None:
        """Close the listener and every connection."""
        self._answering.set()  # let held requests finish
        if self._server is not None:
            await self._server.shutdown()
            self._server = None

    def drop_connections(self) -> None:
        """Fault: close every client connection; the listener stays open."""
        if self._server is None:
            return
        for connection in list(self._server.active_connections.values()):
            connection.close()

    def set_silent(self, silent: bool) -> None:
        """Fault: hold every request unanswered (connections stay open) until cleared."""
        if silent:
            self._answering.clear()
        else:
            self._answering.set()

    def set_exception(self, code: int) -> None:
        """Fault: answer every request with Modbus exception `code` (e.g. 4 SERVER DEVICE
        FAILURE, 6 SERVER DEVICE BUSY); 0 clears it. ValueError for a code Modbus does not
        define."""
        self._exception = ExcCodes(code) if code else None

    async def _action(
        self,
        function_code: int,
        start_address: int,
        address: int,
        count: int,
        registers: list[int],
        set_values: list[int] | list[bool] | None,
    ):
        await self._answering.wait()
        self.requests += 1
        if self._exception is not None:
            return self._exception
        return await self._user_action(
            function_code, start_address, address, count, registers, set_values
        )


def written_block(
    registers: list[int],
    start_address: int,
    block_address: int,
    block_count: int,
    address: int,
    values: list[int] | list[bool],
) -> list[int]:
    """The register block at `block_address` as it is after a client writes `values` at
    `address` (`registers` holds the device's registers from `start_address` on)."""
    base = block_address - start_address
    block = registers[base : base + block_count]
    for i, value in enumerate(values):
        block[address - block_address + i] = int(value)
    return block
