"""Register map of the robot motion interface over Modbus TCP (pure; no I/O).

Holding registers, protocol addresses (0-based, as on the wire), all UINT16:

command block (station writes with FC16, may read with FC3)
  0 POSTURE_SELECT   taught posture number 1..65535 (0: none)
  1 COMMAND          0 none, 1 START (move to POSTURE_SELECT), 2 RESET (clear the alarm);
                     the controller acts on a non-zero write and clears the register to 0
  2 COMMAND_SEQ      station's number for this command; echoed in ACK_SEQ once processed
  3 STATION_HB       station heartbeat, incremented by the station at least every period
status block (controller writes; a client write is refused with exception 02)
  10 STATE           1 idle, 2 moving, 3 in position, 4 alarm
  11 ALARM_CODE      0 none, else see ALARM_TEXT
  12 CURRENT_POSTURE posture the robot stands at, 0 while moving or away from taught postures
  13 TARGET_POSTURE  posture of the last accepted START
  14 ACK_SEQ         COMMAND_SEQ of the last processed command (accepted or rejected)
  15 CONTROLLER_HB   controller heartbeat, incremented every controller cycle
Addresses 4..9 do not exist (exception 02). A COMMAND value other than 0, 1, 2 is refused with
exception 03 (illegal data value).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

from drivers.modbus_codec import RegisterMapError, check_block, check_u16

COMMAND_ADDRESS = 0
COMMAND_COUNT = 4
STATION_HB_ADDRESS = 3
STATUS_ADDRESS = 10
STATUS_COUNT = 6


class RobotState(IntEnum):
    IDLE = 1
    MOVING = 2
    IN_POSITION = 3
    ALARM = 4


class RobotCommand(IntEnum):
    NONE = 0
    START = 1
    RESET = 2


ALARM_POSTURE_NOT_TAUGHT = 10
ALARM_START_WHILE_MOVING = 11
ALARM_STATION_HEARTBEAT_LOST = 20
ALARM_DRIVE_FAULT = 30
ALARM_COLLISION = 40
ALARM_EMERGENCY_STOP = 41

ALARM_TEXT = {
    ALARM_POSTURE_NOT_TAUGHT: "posture number not taught",
    ALARM_START_WHILE_MOVING: "start refused: robot is moving",
    ALARM_STATION_HEARTBEAT_LOST: "station heartbeat lost during motion",
    ALARM_DRIVE_FAULT: "servo drive fault",
    ALARM_COLLISION: "collision detected",
    ALARM_EMERGENCY_STOP: "emergency stop",
}


def alarm_text(code: int) -> str:
    return ALARM_TEXT.get(code, f"controller alarm {code}")


@dataclass(frozen=True)
class CommandBlock:
    posture: int
    command: int
    seq: int
    station_heartbeat: int

    def to_registers(self) -> list[int]:
        return [
            check_u16(self.posture, "POSTURE_SELECT"),
            check_u16(self.command, "COMMAND"),
            check_u16(self.seq, "COMMAND_SEQ"),
            check_u16(self.station_heartbeat, "STATION_HB"),
        ]

    @classmethod
    def from_registers(cls, registers: Sequence[int]) -> CommandBlock:
        posture, command, seq, hb = check_block(registers, COMMAND_COUNT, "robot command block")
        return cls(posture, command, seq, hb)


@dataclass(frozen=True)
class RobotStatus:
    state: RobotState
    alarm_code: int
    current_posture: int
    target_posture: int
    ack_seq: int
    controller_heartbeat: int

    @property
    def alarm(self) -> str | None:
        return alarm_text(self.alarm_code) if self.state is RobotState.ALARM else None

    def to_registers(self) -> list[int]:
        return [
            int(self.state),
            check_u16(self.alarm_code, "ALARM_CODE"),
            check_u16(self.current_posture, "CURRENT_POSTURE"),
            check_u16(self.target_posture, "TARGET_POSTURE"),
            check_u16(self.ack_seq, "ACK_SEQ"),
            check_u16(self.controller_heartbeat, "CONTROLLER_HB"),
        ]

    @classmethod
    def from_registers(cls, registers: Sequence[int]) -> RobotStatus:
        state, alarm, current, target, ack, hb = check_block(
            registers, STATUS_COUNT, "robot status block"
        )
        try:
            robot_state = RobotState(state)
        except ValueError:
            raise RegisterMapError(f"STATE: unknown state code {state}") from None
        if robot_state is RobotState.ALARM and alarm == 0:
            raise RegisterMapError("ALARM_CODE: 0 while STATE is alarm")
        return cls(robot_state, alarm, current, target, ack, hb)


def next_seq(seq: int) -> int:
    """Command sequence numbers run 1..65535 and skip 0 when they wrap."""
    return seq % 0xFFFF + 1
