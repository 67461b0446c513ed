"""What the station needs of the line PLC, independent of the transport."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from drivers.device import Device
from drivers.plc.registers import CellTemperatures, LineStatus, StationState


@runtime_checkable
class LinePlc(Device, Protocol):
    """Body handshake: the PLC presents and clamps a body, the station measures and reports."""

    @property
    def fault(self) -> tuple[int, str] | None:
        """(fault code, meaning) the PLC reports latched, as of the last read on a live link."""
        ...

    async def read_line(self) -> LineStatus: ...

    async def read_temperatures(self) -> CellTemperatures: ...

    async def set_state(self, state: StationState) -> None: ...

    async def wait_for_body(self, timeout_s: float) -> LineStatus: ...

    async def report_result(self, body_seq: int, ok: bool) -> None: ...

    async def wait_released(self, body_seq: int, timeout_s: float) -> LineStatus: ...
