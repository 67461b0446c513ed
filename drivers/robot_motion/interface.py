"""What the station needs of a robot's motion interface, independent of the transport."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from drivers.device import Device
from drivers.robot_motion.registers import RobotStatus


@runtime_checkable
class RobotMotion(Device, Protocol):
    """Posture-numbered moves: the programs live on the robot controller."""

    @property
    def fault(self) -> tuple[int, str] | None:
        """(alarm code, meaning) while the controller is in ALARM (as of the last status read
        on a live link), else None; the alarm holds until `reset_alarm`."""
        ...

    async def read_status(self) -> RobotStatus: ...

    async def start_move(self, posture: int) -> RobotStatus:
        """Command a move; returns the first status that acknowledges the command."""
        ...

    async def wait_in_position(self, posture: int, timeout_s: float) -> RobotStatus: ...

    async def move_to(self, posture: int, timeout_s: float) -> RobotStatus: ...

    async def reset_alarm(self) -> RobotStatus: ...
