"""Pure codec of the measuring arm messages (payloads of the serial line framing).

Requests `AR,<VERB>,<seq>[,arg]`; replies echo verb and seq or are `AR,ER,<seq>,<code>,<name>`.
Stream messages carry the arm's own counter in place of seq: `AR,PT,...` points, `AR,BT,...`
button events. Layout of every field: docs/protocols.md, "Measuring arm".
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from drivers.arm.interface import ArmIdentity, ProbeInfo
from drivers.serial_line.codec import parse_float, parse_int

TALKER = "AR"
STREAM_VERBS = frozenset({"PT", "BT"})


class Verb(StrEnum):
    IDENTIFY = "ID"
    PROBE_SELECT = "PS"
    PROBE_QUERY = "PQ"
    POINT = "PT"
    BUTTON = "BT"
    ERROR = "ER"


class ArmErrorCode(StrEnum):
    """Arm error vocabulary; `number` is the wire code."""

    UNKNOWN_PROBE = "UNKNOWN_PROBE"
    UNKNOWN_COMMAND = "UNKNOWN_COMMAND"
    BAD_REQUEST = "BAD_REQUEST"

    @property
    def number(self) -> int:
        return _NUMBERS[self]

    @classmethod
    def from_number(cls, number: int) -> ArmErrorCode | None:
        return _BY_NUMBER.get(number)


_NUMBERS = {
    ArmErrorCode.UNKNOWN_PROBE: 301,
    ArmErrorCode.UNKNOWN_COMMAND: 201,
    ArmErrorCode.BAD_REQUEST: 202,
}
_BY_NUMBER = {number: code for code, number in _NUMBERS.items()}


@dataclass(frozen=True)
class PointMessage:
    sequence: int
    xyz_mm: np.ndarray
    radius_mm: float
    buttons: int
    device_time_s: float


@dataclass(frozen=True)
class ButtonMessage:
    sequence: int
    button: int
    pressed: bool
    device_time_s: float


def _expect(fields: list[str], verb: Verb, count: int) -> None:
    if fields[1] != verb:
        raise ValueError(f"field verb (#1): expected {verb}, got {fields[1]!r}")
    if len(fields) != count:
        raise ValueError(f"{verb} message: expected {count} fields, got {len(fields)}")


def parse_error(fields: list[str]) -> tuple[int, str]:
    return parse_int(fields, 3, "code"), fields[4] if len(fields) > 4 else ""


def parse_identity(fields: list[str]) -> ArmIdentity:
    _expect(fields, Verb.IDENTIFY, 7)
    return ArmIdentity(vendor=fields[3], model=fields[4], serial=fields[5], firmware=fields[6])


def parse_probe(fields: list[str]) -> ProbeInfo:
    """Reply to PS or PQ: `AR,PS|PQ,<seq>,<name>,<radius_mm>`."""
    if fields[1] not in (Verb.PROBE_SELECT, Verb.PROBE_QUERY):
        raise ValueError(f"field verb (#1): expected PS or PQ, got {fields[1]!r}")
    if len(fields) != 5:
        raise ValueError(f"{fields[1]} reply: expected 5 fields, got {len(fields)}")
    radius = parse_float(fields, 4, "radius_mm")
    if radius <= 0:
        raise ValueError(f"field radius_mm (#4): must be > 0, got {radius}")
    return ProbeInfo(name=fields[3], radius_mm=radius)


def parse_point(fields: list[str]) -> PointMessage:
    """`AR,PT,<count>,<x_mm>,<y_mm>,<z_mm>,<radius_mm>,<buttons>,<t_s>`."""
    _expect(fields, Verb.POINT, 9)
    xyz = [parse_float(fields, 3 + i, name) for i, name in enumerate(("x_mm", "y_mm", "z_mm"))]
    radius = parse_float(fields, 6, "radius_mm")
    if radius <= 0:
        raise ValueError(f"field radius_mm (#6): must be > 0, got {radius}")
    buttons = parse_int(fields, 7, "buttons")
    if buttons < 0:
        raise ValueError(f"field buttons (#7): must be >= 0, got {buttons}")
    return PointMessage(
        sequence=parse_int(fields, 2, "count"),
        xyz_mm=np.array(xyz),
        radius_mm=radius,
        buttons=buttons,
        device_time_s=parse_float(fields, 8, "device_time_s"),
    )


def parse_button(fields: list[str]) -> ButtonMessage:
    """`AR,BT,<count>,<button>,<DOWN|UP>,<t_s>`."""
    _expect(fields, Verb.BUTTON, 6)
    state = fields[4]
    if state not in ("DOWN", "UP"):
        raise ValueError(f"field state (#4): expected DOWN or UP, got {state!r}")
    button = parse_int(fields, 3, "button")
    if button < 1:
        raise ValueError(f"field button (#3): must be >= 1, got {button}")
    return ButtonMessage(
        sequence=parse_int(fields, 2, "count"),
        button=button,
        pressed=state == "DOWN",
        device_time_s=parse_float(fields, 5, "device_time_s"),
    )
