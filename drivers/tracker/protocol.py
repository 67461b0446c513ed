"""Pure codec of the laser tracker messages (payloads of the serial line framing).

Requests `TK,<VERB>,<seq>`; replies echo verb and seq, or are `TK,ER,<seq>,<code>,<name>`.
Byte-level layout and the meaning of every field: docs/protocols.md, "Laser tracker".
Parsers raise ValueError naming the field; the driver turns it into ProtocolError.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from drivers.serial_line.codec import parse_float, parse_int
from drivers.tracker.interface import TrackerIdentity, TrackerStatus

TALKER = "TK"


class Verb(StrEnum):
    IDENTIFY = "ID"
    STATUS = "ST"
    INITIALIZE = "IN"
    MEASURE = "MS"
    ERROR = "ER"


class TrackerErrorCode(StrEnum):
    """Error vocabulary of the tracker (after Leica emScon/LMF); `number` is the wire code."""

    NOT_INITIALISED = "NOT_INITIALISED"
    NOT_WARMED_UP = "NOT_WARMED_UP"
    NOT_STABLE = "NOT_STABLE"
    BEAM_BROKEN = "BEAM_BROKEN"
    OUT_OF_RANGE = "OUT_OF_RANGE"
    METEO_INVALID = "METEO_INVALID"
    BUSY = "BUSY"
    UNKNOWN_COMMAND = "UNKNOWN_COMMAND"
    BAD_REQUEST = "BAD_REQUEST"

    @property
    def number(self) -> int:
        return _NUMBERS[self]

    @property
    def description(self) -> str:
        return _DESCRIPTIONS[self]

    @classmethod
    def from_number(cls, number: int) -> TrackerErrorCode | None:
        return _BY_NUMBER.get(number)


_NUMBERS = {
    TrackerErrorCode.NOT_INITIALISED: 101,
    TrackerErrorCode.NOT_WARMED_UP: 102,
    TrackerErrorCode.NOT_STABLE: 103,
    TrackerErrorCode.BEAM_BROKEN: 104,
    TrackerErrorCode.OUT_OF_RANGE: 105,
    TrackerErrorCode.METEO_INVALID: 106,
    TrackerErrorCode.BUSY: 107,
    TrackerErrorCode.UNKNOWN_COMMAND: 201,
    TrackerErrorCode.BAD_REQUEST: 202,
}
_BY_NUMBER = {number: code for code, number in _NUMBERS.items()}
_DESCRIPTIONS = {
    TrackerErrorCode.NOT_INITIALISED: "tracker not initialised",
    TrackerErrorCode.NOT_WARMED_UP: "sensor not warmed up",
    TrackerErrorCode.NOT_STABLE: "sensor or target not stable",
    TrackerErrorCode.BEAM_BROKEN: "target missing / beam broken",
    TrackerErrorCode.OUT_OF_RANGE: "distance out of range",
    TrackerErrorCode.METEO_INVALID: "meteo data invalid",
    TrackerErrorCode.BUSY: "busy with another command",
    TrackerErrorCode.UNKNOWN_COMMAND: "unknown command",
    TrackerErrorCode.BAD_REQUEST: "malformed request",
}

STATES = ("NOT_INITIALISED", "WARMING_UP", "READY")


@dataclass(frozen=True)
class ErrorReply:
    """`TK,ER,<seq>,<number>,<name>`; code is None for a number this codec does not know."""

    number: int
    name: str
    code: TrackerErrorCode | None


@dataclass(frozen=True)
class MeasureReply:
    sequence: int
    xyz_mm: np.ndarray
    std_mm: np.ndarray
    status: str
    device_time_s: float


def parse_error(fields: list[str]) -> ErrorReply:
    number = parse_int(fields, 3, "code")
    name = fields[4] if len(fields) > 4 else ""
    return ErrorReply(number, name, TrackerErrorCode.from_number(number))


def _expect(fields: list[str], verb: Verb, count: int) -> None:
    if fields[1] != verb:
        raise ValueError(f"field verb (#1): expected {verb}, got {fields[1]!r}")
    if len(fields) != count:
        raise ValueError(f"{verb} reply: expected {count} fields, got {len(fields)}")


def parse_identity(fields: list[str]) -> TrackerIdentity:
    _expect(fields, Verb.IDENTIFY, 7)
    return TrackerIdentity(vendor=fields[3], model=fields[4], serial=fields[5], firmware=fields[6])


def parse_status(fields: list[str]) -> TrackerStatus:
    _expect(fields, Verb.STATUS, 10)
    state = fields[3]
    if state not in STATES:
        raise ValueError(f"field state (#3): expected one of {STATES}, got {state!r}")
    beam, meteo = fields[5], fields[6]
    if beam not in ("LOCKED", "BROKEN"):
        raise ValueError(f"field beam (#5): expected LOCKED or BROKEN, got {beam!r}")
    if meteo not in ("OK", "INVALID"):
        raise ValueError(f"field meteo (#6): expected OK or INVALID, got {meteo!r}")
    return TrackerStatus(
        state=state,
        warmup_remaining_s=parse_float(fields, 4, "warmup_remaining_s"),
        beam_locked=beam == "LOCKED",
        meteo_valid=meteo == "OK",
        air_temperature_degc=parse_float(fields, 7, "air_temperature_degc"),
        air_pressure_hpa=parse_float(fields, 8, "air_pressure_hpa"),
        humidity_pct=parse_float(fields, 9, "humidity_pct"),
    )


def parse_initialize(fields: list[str]) -> None:
    _expect(fields, Verb.INITIALIZE, 4)
    if fields[3] != "OK":
        raise ValueError(f"field result (#3): expected OK, got {fields[3]!r}")


def parse_measure(fields: list[str]) -> MeasureReply:
    _expect(fields, Verb.MEASURE, 12)
    sequence = parse_int(fields, 3, "count")
    names = ("x_mm", "y_mm", "z_mm", "sx_mm", "sy_mm", "sz_mm")
    values = [parse_float(fields, 4 + i, name) for i, name in enumerate(names)]
    std = np.array(values[3:])
    if np.any(std < 0):
        raise ValueError(f"fields sx_mm..sz_mm (#7-9): negative standard deviation {std}")
    return MeasureReply(
        sequence=sequence,
        xyz_mm=np.array(values[:3]),
        std_mm=std,
        status=fields[10],
        device_time_s=parse_float(fields, 11, "device_time_s"),
    )
