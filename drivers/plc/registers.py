"""Register map of the line PLC handshake over Modbus TCP (pure; no I/O).

Holding registers, protocol addresses (0-based, as on the wire), UINT16 unless noted:

PLC block (the PLC writes; a client write is refused with exception 02)
  0      PLC_HB        PLC heartbeat, incremented every PLC cycle
  1      LINE_FLAGS    bit 0 body present, bit 1 fixture clamped, bit 2 body id valid
  2      BODY_SEQ      number of the body in the station (1..65535, skips 0 on wrap; 0: none)
  3      PLC_FAULT     0 none, else see FAULT_TEXT
  4..12  BODY_ID       VIN, 17 ASCII characters, 2 per register, first character in the high
                       byte of register 4, byte 18 is 0x00 (see drivers.modbus_codec)
station block (the station writes with FC16)
  20     STATION_HB    station heartbeat
  21     STATION_STATE 0 off, 1 ready, 2 busy, 3 done
  22     RESULT        0 none, 1 OK, 2 NOK
  23     RESULT_SEQ    BODY_SEQ that RESULT belongs to
temperature block (the PLC writes; read with FC03 30..32, apart from the handshake)
  30     CELL_AIR_T    INT16 two's complement, 0.01 °C: air temperature in the cell
  31     BODY_T        INT16 two's complement, 0.01 °C: the body in the station (contact sensor)
  32     TEMP_FLAGS    bit 0 CELL_AIR_T valid, bit 1 BODY_T valid (an invalid value reads 0)
Addresses 13..19 and 24..29 do not exist (exception 02); STATION_STATE > 3 or RESULT > 2 is
refused with exception 03. DONE, RESULT and RESULT_SEQ are written together in one request
(21..23).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

from drivers.modbus_codec import (
    RegisterMapError,
    check_block,
    check_u16,
    registers_to_text,
    text_to_registers,
)

PLC_ADDRESS = 0
PLC_COUNT = 13
BODY_ID_OFFSET = 4
BODY_ID_REGISTERS = 9
VIN_LENGTH = 17
STATION_ADDRESS = 20
STATION_COUNT = 4
STATION_HB_ADDRESS = 20
STATION_STATE_ADDRESS = 21
TEMP_ADDRESS = 30
TEMP_COUNT = 3
TEMP_SCALE_C = 0.01
FLAG_CELL_T_VALID = 1 << 0
FLAG_BODY_T_VALID = 1 << 1

FLAG_BODY_PRESENT = 1 << 0
FLAG_FIXTURE_CLAMPED = 1 << 1
FLAG_BODY_ID_VALID = 1 << 2
_FLAGS_DEFINED = FLAG_BODY_PRESENT | FLAG_FIXTURE_CLAMPED | FLAG_BODY_ID_VALID

FAULT_RESULT_WRONG_BODY = 10
FAULT_DONE_WITHOUT_RESULT = 11
FAULT_STATION_HEARTBEAT_LOST = 20
FAULT_CLAMP_FAILURE = 30
FAULT_TEXT = {
    FAULT_RESULT_WRONG_BODY: "result written for another body (RESULT_SEQ != BODY_SEQ)",
    FAULT_DONE_WITHOUT_RESULT: "station done without a result",
    FAULT_STATION_HEARTBEAT_LOST: "station heartbeat lost while busy",
    FAULT_CLAMP_FAILURE: "fixture clamp failure",
}

# ISO 3779 VIN: 17 characters, digits and capital letters without I, O and Q.
_VIN = re.compile(r"[A-HJ-NPR-Z0-9]{17}")


class StationState(IntEnum):
    OFF = 0
    READY = 1
    BUSY = 2
    DONE = 3


class Result(IntEnum):
    NONE = 0
    OK = 1
    NOK = 2


def fault_text(code: int) -> str:
    return FAULT_TEXT.get(code, f"PLC fault {code}")


def check_vin(vin: str) -> str:
    if not _VIN.fullmatch(vin):
        raise RegisterMapError(f"BODY_ID: {vin!r} is not a VIN (17 of 0-9, A-Z without I, O, Q)")
    return vin


def vin_to_registers(vin: str) -> list[int]:
    return text_to_registers(check_vin(vin), BODY_ID_REGISTERS, "BODY_ID")


def registers_to_vin(registers: Sequence[int]) -> str:
    return check_vin(registers_to_text(registers, "BODY_ID"))


@dataclass(frozen=True)
class LineStatus:
    """The PLC block. body_id is None unless the PLC flags it valid."""

    plc_heartbeat: int
    body_present: bool
    fixture_clamped: bool
    body_seq: int
    fault_code: int
    body_id: str | None

    @property
    def body_ready(self) -> bool:
        """A body to measure: present, clamped, identified, no fault."""
        return (
            self.body_present
            and self.fixture_clamped
            and self.body_id is not None
            and self.fault_code == 0
        )

    def to_registers(self) -> list[int]:
        flags = (
            (FLAG_BODY_PRESENT if self.body_present else 0)
            | (FLAG_FIXTURE_CLAMPED if self.fixture_clamped else 0)
            | (FLAG_BODY_ID_VALID if self.body_id is not None else 0)
        )
        vin = [0] * BODY_ID_REGISTERS if self.body_id is None else vin_to_registers(self.body_id)
        return [
            check_u16(self.plc_heartbeat, "PLC_HB"),
            flags,
            check_u16(self.body_seq, "BODY_SEQ"),
            check_u16(self.fault_code, "PLC_FAULT"),
            *vin,
        ]

    @classmethod
    def from_registers(cls, registers: Sequence[int]) -> LineStatus:
        values = check_block(registers, PLC_COUNT, "PLC block")
        hb, flags, seq, fault = values[:BODY_ID_OFFSET]
        if flags & ~_FLAGS_DEFINED:
            raise RegisterMapError(f"LINE_FLAGS: undefined bits set in 0x{flags:04X}")
        body_id = None
        if flags & FLAG_BODY_ID_VALID:
            body_id = registers_to_vin(values[BODY_ID_OFFSET:])
        return cls(
            plc_heartbeat=hb,
            body_present=bool(flags & FLAG_BODY_PRESENT),
            fixture_clamped=bool(flags & FLAG_FIXTURE_CLAMPED),
            body_seq=seq,
            fault_code=fault,
            body_id=body_id,
        )


@dataclass(frozen=True)
class StationBlock:
    station_heartbeat: int
    state: StationState
    result: Result
    result_seq: int

    def to_registers(self) -> list[int]:
        return [
            check_u16(self.station_heartbeat, "STATION_HB"),
            int(self.state),
            int(self.result),
            check_u16(self.result_seq, "RESULT_SEQ"),
        ]

    @classmethod
    def from_registers(cls, registers: Sequence[int]) -> StationBlock:
        hb, state, result, seq = check_block(registers, STATION_COUNT, "station block")
        try:
            station_state = StationState(state)
        except ValueError:
            raise RegisterMapError(f"STATION_STATE: unknown state {state}") from None
        try:
            station_result = Result(result)
        except ValueError:
            raise RegisterMapError(f"RESULT: unknown result {result}") from None
        return cls(hb, station_state, station_result, seq)


def _int16(value: int) -> int:
    """A register (0..65535, checked by `check_block`) read as INT16 two's complement."""
    return value - 0x10000 if value & 0x8000 else value


def _temperature_register(value_c: float | None, field: str) -> int:
    if value_c is None:
        return 0
    counts = round(value_c / TEMP_SCALE_C)
    if not -0x8000 <= counts <= 0x7FFF:
        raise RegisterMapError(f"{field}: {value_c!r} °C outside the INT16 range of 0.01 °C")
    return counts & 0xFFFF


@dataclass(frozen=True)
class CellTemperatures:
    """The temperature block (°C, 0.01 °C resolution); None where the PLC flags it invalid."""

    cell_c: float | None
    body_c: float | None

    def to_registers(self) -> list[int]:
        flags = (FLAG_CELL_T_VALID if self.cell_c is not None else 0) | (
            FLAG_BODY_T_VALID if self.body_c is not None else 0
        )
        return [
            _temperature_register(self.cell_c, "CELL_AIR_T"),
            _temperature_register(self.body_c, "BODY_T"),
            flags,
        ]

    @classmethod
    def from_registers(cls, registers: Sequence[int]) -> CellTemperatures:
        cell, body, flags = check_block(registers, TEMP_COUNT, "temperature block")
        if flags & ~(FLAG_CELL_T_VALID | FLAG_BODY_T_VALID):
            raise RegisterMapError(f"TEMP_FLAGS: undefined bits set in 0x{flags:04X}")
        return cls(
            cell_c=_int16(cell) * TEMP_SCALE_C if flags & FLAG_CELL_T_VALID else None,
            body_c=_int16(body) * TEMP_SCALE_C if flags & FLAG_BODY_T_VALID else None,
        )
