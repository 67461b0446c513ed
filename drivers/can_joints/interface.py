"""What the station needs of a robot's joint readout, independent of the bus."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from drivers.can_joints.assembler import JointVector
from drivers.health import Health


@runtime_checkable
class JointReadout(Protocol):
    """Latest consistent joint vector of one robot (radians, axis order 1..6)."""

    async def connect(self) -> None: ...

    async def close(self) -> None: ...

    def read_joints(self, max_age_s: float | None = None) -> JointVector:
        """Latest vector; StaleData when older than max_age_s (config default when None)."""
        ...

    async def next_joints(self, timeout_s: float) -> JointVector:
        """The next vector completed after the call; DeviceTimeout after timeout_s."""
        ...

    def health(self) -> Health: ...
