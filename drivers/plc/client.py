"""Line PLC handshake over Modbus TCP (register map in `drivers.plc.registers`).

Station side of one body: set READY, `wait_for_body` (present, clamped, VIN valid), set BUSY,
measure, `report_result` (DONE + RESULT + RESULT_SEQ in one write), `wait_released`, READY.
A PLC fault raises DeviceReportedError with the fault code in the waits. The PLC block is read as
part of every (re)connect and then with every heartbeat, so `fault` (the PLC's latched fault
register, also in the health's `extra["plc_fault"]`) is known before the link counts as up.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from dataclasses import dataclass

from drivers.errors import DeviceReportedError, DeviceTimeout, ProtocolError, StaleData
from drivers.modbus_codec import RegisterMapError, check_u16
from drivers.modbus_tcp import ModbusTcpConfig, ModbusTcpDevice
from drivers.plc.registers import (
    PLC_ADDRESS,
    PLC_COUNT,
    STATION_HB_ADDRESS,
    STATION_STATE_ADDRESS,
    TEMP_ADDRESS,
    TEMP_COUNT,
    CellTemperatures,
    LineStatus,
    Result,
    StationState,
    fault_text,
)


@dataclass(frozen=True)
class PlcConfig:
    """modbus: server address, link timing, heartbeats; poll_period_s: polling while waiting."""

    modbus: ModbusTcpConfig
    name: str = "line_plc"
    poll_period_s: float = 0.02

    def __post_init__(self) -> None:
        if not self.poll_period_s > 0:
            raise ValueError(f"poll_period_s: must be > 0, got {self.poll_period_s!r}")


class ModbusLinePlc(ModbusTcpDevice):
    """`LinePlc` over Modbus TCP."""

    station_heartbeat_address = STATION_HB_ADDRESS

    def __init__(self, config: PlcConfig) -> None:
        super().__init__(config.name, config.modbus)
        self.config = config
        self._fault: int | None = None  # PLC_FAULT as last read on this link (None: not yet)

    @property
    def fault(self) -> tuple[int, str] | None:
        """(PLC_FAULT, its meaning) while connected and the PLC reports a fault, else None."""
        if not self.connected or not self._fault:
            return None
        return self._fault, fault_text(self._fault)

    async def _open(self) -> None:
        """Connect, then read the PLC block once (its fault register before the link is up)."""
        self._observe(None)
        await super()._open()
        what = "read PLC block on connect"
        reply = await self._call(
            what,
            lambda c: c.read_holding_registers(
                PLC_ADDRESS, count=PLC_COUNT, device_id=self.modbus.device_id
            ),
        )
        self._parse(list(reply.registers))

    async def read_line(self) -> LineStatus:
        """The PLC block; ProtocolError on a malformed block (e.g. an invalid VIN), StaleData
        when the PLC heartbeat stopped changing."""
        registers = await self._read(PLC_ADDRESS, PLC_COUNT, "read PLC block")
        status = self._parse(registers)
        try:
            self._check_peer_heartbeat(status.plc_heartbeat, "PLC")
        except StaleData as exc:
            self._health.error("stale_data", str(exc))
            raise
        return status

    def _parse(self, registers: list[int]) -> LineStatus:
        try:
            status = LineStatus.from_registers(registers)
        except RegisterMapError as exc:
            self._health.error("protocol_errors", str(exc))
            raise ProtocolError(self.name, f"PLC block: {exc}") from exc
        self._observe(status.fault_code)
        return status

    def _observe(self, code: int | None) -> None:
        if code != self._fault:
            if code:
                self._health.error("device_errors", f"PLC fault {code}: {fault_text(code)}")
            self._fault = code
        plc_fault = {"code": code, "text": fault_text(code)} if code else None
        self._health.extra["plc_fault"] = plc_fault

    async def read_temperatures(self) -> CellTemperatures:
        """Cell air and body temperature (°C; None where the PLC flags its sensor invalid);
        ProtocolError on a malformed block."""
        registers = await self._read(TEMP_ADDRESS, TEMP_COUNT, "read temperature block")
        try:
            return CellTemperatures.from_registers(registers)
        except RegisterMapError as exc:
            self._health.error("protocol_errors", str(exc))
            raise ProtocolError(self.name, f"temperature block: {exc}") from exc

    async def set_state(self, state: StationState) -> None:
        await self._write(STATION_STATE_ADDRESS, [int(state)], f"set state {state.name}")

    async def report_result(self, body_seq: int, ok: bool) -> None:
        """DONE with OK/NOK for body `body_seq`, written in one request."""
        check_u16(body_seq, "body_seq")
        result = Result.OK if ok else Result.NOK
        await self._write(
            STATION_STATE_ADDRESS,
            [int(StationState.DONE), int(result), body_seq],
            f"result {result.name} for body {body_seq}",
        )

    async def wait_for_body(self, timeout_s: float) -> LineStatus:
        """Poll until a body is present, clamped and identified; DeviceTimeout after timeout_s."""
        return await self._wait(lambda s: s.body_ready, "a clamped, identified body", timeout_s)

    async def wait_released(self, body_seq: int, timeout_s: float) -> LineStatus:
        """Poll until body `body_seq` left (unclamped, not present)."""

        def gone(status: LineStatus) -> bool:
            return not status.body_present or status.body_seq != body_seq

        return await self._wait(gone, f"release of body {body_seq}", timeout_s)

    async def _wait(
        self, done: Callable[[LineStatus], bool], what: str, timeout_s: float
    ) -> LineStatus:
        deadline = time.monotonic() + timeout_s
        while True:
            status = await self.read_line()
            if status.fault_code:
                raise DeviceReportedError(
                    self.name, str(status.fault_code), fault_text(status.fault_code)
                )
            if done(status):
                return status
            if time.monotonic() > deadline:
                message = f"no {what} within {timeout_s} s"
                self._health.error("timeouts", message)
                raise DeviceTimeout(self.name, message)
            await asyncio.sleep(self.config.poll_period_s)

    async def _poll_peer(self) -> None:
        await self.read_line()
