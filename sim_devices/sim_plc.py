"""Simulated line PLC over Modbus TCP: presents a sequence of bodies and runs the handshake.

Cycle per body: when the station is READY and a body is left, the PLC loads it (BODY_SEQ,
BODY_ID, present + id valid), clamps it after `clamp_s`, waits for the station's DONE with a
result for that BODY_SEQ, unclamps (`unclamp_s`), releases it (`transfer_s`) and waits for READY
again. Times are multiplied by `time_scale`. `on_body` tells the world each step
(loaded/clamped/result/released). Register map: docs/protocols.md.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import Enum, IntEnum

from pymodbus.constants import ExcCodes
from pymodbus.simulator import DataType, SimData

from sim_devices.modbus_sim import ModbusSimServer, written_block

log = logging.getLogger(__name__)

# Register map of docs/protocols.md, written out here on purpose: the sim is a
# second implementation of the documented protocol and does not import the driver's codec.
_PLC_ADDRESS, _PLC_COUNT = 0, 13  # heartbeat, flags, body seq, fault, 9 registers of VIN
_STATION_ADDRESS, _STATION_COUNT = 20, 4  # heartbeat, state, result, result seq
_TEMP_ADDRESS, _TEMP_COUNT = 30, 3  # cell air, body (INT16, 0.01 °C), validity flags
_FLAG_CELL_T, _FLAG_BODY_T = 0x1, 0x2
_FLAG_PRESENT, _FLAG_CLAMPED, _FLAG_ID_VALID = 0x1, 0x2, 0x4
_VIN_REGISTERS = 9
_VIN = re.compile(r"[A-HJ-NPR-Z0-9]{17}")
FAULT_RESULT_WRONG_BODY = 10
FAULT_DONE_WITHOUT_RESULT = 11
FAULT_STATION_HEARTBEAT_LOST = 20


class StationState(IntEnum):
    OFF = 0
    READY = 1
    BUSY = 2
    DONE = 3


class Result(IntEnum):
    NONE = 0
    OK = 1
    NOK = 2


@dataclass(frozen=True)
class StationBlock:
    """Registers 20..23 as the station last wrote them."""

    station_heartbeat: int
    state: StationState
    result: Result
    result_seq: int


def temperature_registers(cell_c: float | None, body_c: float | None) -> list[int]:
    """Registers 30..32: INT16 two's complement in 0.01 °C, then the validity flags."""

    def counts(value: float | None) -> int:
        return 0 if value is None else round(value * 100.0) & 0xFFFF

    flags = (_FLAG_CELL_T if cell_c is not None else 0) | (
        _FLAG_BODY_T if body_c is not None else 0
    )
    return [counts(cell_c), counts(body_c), flags]


def _vin_registers(vin: str) -> list[int]:
    """17 ASCII characters, two per register, first character in the high byte, 0x00 pad."""
    raw = vin.encode("ascii").ljust(2 * _VIN_REGISTERS, b"\x00")
    return [int.from_bytes(raw[i : i + 2], "big") for i in range(0, len(raw), 2)]


@dataclass(frozen=True)
class SimPlcConfig:
    """bodies: VINs presented in order. station_watchdog_s: while the station is BUSY its
    heartbeat must change within this time (not scaled), else fault 20."""

    bodies: Sequence[str]
    clamp_s: float = 0.5
    unclamp_s: float = 0.3
    transfer_s: float = 2.0
    time_scale: float = 1.0
    station_watchdog_s: float = 1.0
    cycle_s: float = 0.01
    device_id: int = 1
    name: str = "sim_plc"

    def __post_init__(self) -> None:
        for i, vin in enumerate(self.bodies):
            if not _VIN.fullmatch(vin):
                raise ValueError(f"bodies[{i}]: {vin!r} is not a VIN (17 of 0-9, A-Z but I O Q)")
        for key in ("clamp_s", "unclamp_s", "transfer_s"):
            if getattr(self, key) < 0:
                raise ValueError(f"{key}: must be >= 0")
        for key in ("time_scale", "station_watchdog_s", "cycle_s"):
            if not getattr(self, key) > 0:
                raise ValueError(f"{key}: must be > 0")


class Phase(Enum):
    EMPTY = "empty"
    CLAMPING = "clamping"
    IN_STATION = "in_station"
    UNCLAMPING = "unclamping"
    RELEASING = "releasing"


@dataclass(frozen=True)
class BodyEvent:
    """kind: "loaded", "clamped", "result", "released"; result set for "result" only."""

    kind: str
    body_id: str
    body_seq: int
    t_mono_s: float
    result: Result | None = None


@dataclass
class PlcLogic:
    """Handshake state machine; methods take `now` (monotonic s) and return BodyEvents."""

    config: SimPlcConfig
    phase: Phase = Phase.EMPTY
    next_body: int = 0
    body_seq: int = 0
    body_id: str | None = None
    clamped: bool = False
    fault_code: int = 0
    phase_end: float = 0.0
    station: StationBlock = field(
        default_factory=lambda: StationBlock(0, StationState.OFF, Result.NONE, 0)
    )
    station_hb_changed: float = 0.0
    results: list[tuple[str, Result]] = field(default_factory=list)

    def plc_registers(self, plc_hb: int) -> list[int]:
        """The PLC block, registers 0..12."""
        flags = 0
        vin = [0] * _VIN_REGISTERS
        if self.body_id is not None:
            flags = _FLAG_PRESENT | _FLAG_ID_VALID | (_FLAG_CLAMPED if self.clamped else 0)
            vin = _vin_registers(self.body_id)
        return [plc_hb, flags, self.body_seq, self.fault_code, *vin]

    def station_write(self, block: StationBlock, now: float) -> list[BodyEvent]:
        if block.station_heartbeat != self.station.station_heartbeat:
            self.station_hb_changed = now
        self.station = block
        return self.update(now)

    def update(self, now: float) -> list[BodyEvent]:
        cfg = self.config
        events: list[BodyEvent] = []
        if self.fault_code:
            return events
        state = self.station.state
        if (
            state is StationState.BUSY
            and self.phase is Phase.IN_STATION
            and now - self.station_hb_changed > cfg.station_watchdog_s
        ):
            self.fault_code = FAULT_STATION_HEARTBEAT_LOST
            return events
        if self.phase is Phase.EMPTY:
            if state is StationState.READY and self.next_body < len(cfg.bodies):
                self.body_id = cfg.bodies[self.next_body]
                self.next_body += 1
                self.body_seq = self.body_seq % 0xFFFF + 1
                self.phase, self.phase_end = Phase.CLAMPING, now + cfg.clamp_s * cfg.time_scale
                events.append(BodyEvent("loaded", self.body_id, self.body_seq, now))
        elif self.phase is Phase.CLAMPING:
            if now >= self.phase_end:
                self.clamped, self.phase = True, Phase.IN_STATION
                self.station_hb_changed = now
                events.append(self._event("clamped", now))
        elif self.phase is Phase.IN_STATION:
            if state is StationState.DONE:
                if self.station.result is Result.NONE:
                    self.fault_code = FAULT_DONE_WITHOUT_RESULT
                elif self.station.result_seq != self.body_seq:
                    self.fault_code = FAULT_RESULT_WRONG_BODY
                else:
                    assert self.body_id is not None
                    self.results.append((self.body_id, self.station.result))
                    events.append(self._event("result", now, self.station.result))
                    self.phase = Phase.UNCLAMPING
                    self.phase_end = now + cfg.unclamp_s * cfg.time_scale
        elif self.phase is Phase.UNCLAMPING:
            if now >= self.phase_end:
                self.clamped, self.phase = False, Phase.RELEASING
                self.phase_end = now + cfg.transfer_s * cfg.time_scale
        elif self.phase is Phase.RELEASING and now >= self.phase_end:
            events.append(self._event("released", now))
            self.body_id, self.phase = None, Phase.EMPTY
        return events

    def _event(self, kind: str, now: float, result: Result | None = None) -> BodyEvent:
        assert self.body_id is not None
        return BodyEvent(kind, self.body_id, self.body_seq, now, result)


class SimLinePlc:
    """The simulated PLC on Modbus TCP host:port (0: a free port, see `port` after start).
    `temperatures()` gives (cell air, body) in °C as its sensors read them now (None: that
    sensor invalid); without it both read invalid."""

    def __init__(
        self,
        config: SimPlcConfig,
        on_body: Callable[[BodyEvent], None] | None = None,
        host: str = "127.0.0.1",
        port: int = 0,
        temperatures: Callable[[], tuple[float | None, float | None]] | None = None,
    ) -> None:
        self.config = config
        self.logic = PlcLogic(config)
        self.on_body = on_body
        self.temperatures = temperatures
        self.plc_hb = 0
        self._task: asyncio.Task[None] | None = None
        self.modbus = ModbusSimServer(
            config.name,
            [
                SimData(_PLC_ADDRESS, count=_PLC_COUNT, datatype=DataType.REGISTERS, readonly=True),
                SimData(_STATION_ADDRESS, count=_STATION_COUNT, datatype=DataType.REGISTERS),
                SimData(
                    _TEMP_ADDRESS, count=_TEMP_COUNT, datatype=DataType.REGISTERS, readonly=True
                ),
            ],
            self._modbus_action,
            device_id=config.device_id,
            host=host,
            port=port,
        )

    @property
    def port(self) -> int:
        return self.modbus.port

    async def start(self) -> None:
        await self.modbus.start()
        self._task = asyncio.get_running_loop().create_task(self._cycle())

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        await self.modbus.stop()

    def inject_fault(self, code: int) -> None:
        """Fault: PLC_FAULT = code (0 clears it, as the line does; the station heartbeat
        watchdog starts over from then, as a PLC's timer does on a fault reset)."""
        self.logic.fault_code = code
        if not code:
            self.logic.station_hb_changed = time.monotonic()

    def _emit(self, events: list[BodyEvent]) -> None:
        for event in events:
            log.info("%s: body %s %s", self.config.name, event.body_id, event.kind)
            if self.on_body is not None:
                self.on_body(event)

    async def _cycle(self) -> None:
        while True:
            await asyncio.sleep(self.config.cycle_s)
            self.plc_hb = (self.plc_hb + 1) & 0xFFFF
            self._emit(self.logic.update(time.monotonic()))

    async def _modbus_action(
        self,
        function_code: int,
        start_address: int,
        address: int,
        count: int,
        registers: list[int],
        set_values: list[int] | list[bool] | None,
    ) -> ExcCodes | None:
        now = time.monotonic()
        if set_values is not None:
            block = written_block(
                registers, start_address, _STATION_ADDRESS, _STATION_COUNT, address, set_values
            )
            heartbeat, state, result, result_seq = block
            if state not in tuple(StationState) or result not in tuple(Result):
                return ExcCodes.ILLEGAL_VALUE
            written = StationBlock(heartbeat, StationState(state), Result(result), result_seq)
            self._emit(self.logic.station_write(written, now))
        else:
            self._emit(self.logic.update(now))
        base = _PLC_ADDRESS - start_address
        registers[base : base + _PLC_COUNT] = self.logic.plc_registers(self.plc_hb)
        cell_c, body_c = self.temperatures() if self.temperatures is not None else (None, None)
        base = _TEMP_ADDRESS - start_address
        registers[base : base + _TEMP_COUNT] = temperature_registers(cell_c, body_c)
        return None
