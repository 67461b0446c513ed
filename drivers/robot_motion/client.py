"""Robot motion over Modbus TCP: select a posture, start, follow the status (register map in
`drivers.robot_motion.registers`). An alarm raises DeviceReportedError with the alarm code."""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass

from drivers.errors import DeviceReportedError, DeviceTimeout, ProtocolError, StaleData
from drivers.modbus_codec import RegisterMapError, check_u16
from drivers.modbus_tcp import ModbusTcpConfig, ModbusTcpDevice
from drivers.robot_motion.registers import (
    COMMAND_ADDRESS,
    STATION_HB_ADDRESS,
    STATUS_ADDRESS,
    STATUS_COUNT,
    CommandBlock,
    RobotCommand,
    RobotState,
    RobotStatus,
    alarm_text,
    next_seq,
)


@dataclass(frozen=True)
class RobotMotionConfig:
    """modbus: server address, link timing, heartbeats. ack_timeout_s: limit for the controller
    to echo a command's sequence number; poll_period_s: status polling while waiting."""

    modbus: ModbusTcpConfig
    name: str = "robot_motion"
    ack_timeout_s: float = 1.0
    poll_period_s: float = 0.02

    def __post_init__(self) -> None:
        for key in ("ack_timeout_s", "poll_period_s"):
            if not getattr(self, key) > 0:
                raise ValueError(f"{key}: must be > 0, got {getattr(self, key)!r}")


class ModbusRobotMotion(ModbusTcpDevice):
    """`RobotMotion` over Modbus TCP. One command at a time (a lock serialises them)."""

    station_heartbeat_address = STATION_HB_ADDRESS

    def __init__(self, config: RobotMotionConfig) -> None:
        super().__init__(config.name, config.modbus)
        self.config = config
        self._seq = 0
        self._command_lock = asyncio.Lock()
        self._alarm = 0  # ALARM_CODE while the last status read was ALARM, else 0

    @property
    def fault(self) -> tuple[int, str] | None:
        if not self.connected or not self._alarm:
            return None
        return self._alarm, alarm_text(self._alarm)

    async def read_status(self) -> RobotStatus:
        """One status read; StaleData when the controller heartbeat stopped changing."""
        registers = await self._read(STATUS_ADDRESS, STATUS_COUNT, "read status")
        try:
            status = RobotStatus.from_registers(registers)
        except RegisterMapError as exc:
            self._health.error("protocol_errors", str(exc))
            raise ProtocolError(self.name, f"status block {registers}: {exc}") from exc
        self._alarm = status.alarm_code if status.state is RobotState.ALARM else 0
        alarm = {"code": self._alarm, "text": alarm_text(self._alarm)} if self._alarm else None
        self._health.extra["alarm"] = alarm
        try:
            self._check_peer_heartbeat(status.controller_heartbeat, "controller")
        except StaleData as exc:
            self._health.error("stale_data", str(exc))
            raise
        return status

    async def start_move(self, posture: int) -> RobotStatus:
        """Write posture + START; returns the status that acknowledges it (state moving, or
        already in position). DeviceReportedError when the controller answers with an alarm."""
        check_u16(posture, "posture")
        if posture == 0:
            raise ValueError("posture: 0 is 'none'; taught postures are 1..65535")
        return await self._command(posture, RobotCommand.START)

    async def reset_alarm(self) -> RobotStatus:
        return await self._command(0, RobotCommand.RESET)

    async def wait_in_position(self, posture: int, timeout_s: float) -> RobotStatus:
        """Poll until in position at `posture`; DeviceTimeout after timeout_s, alarm -> error."""
        deadline = time.monotonic() + timeout_s
        while True:
            status = await self.read_status()
            self._raise_alarm(status)
            if status.state is RobotState.IN_POSITION and status.current_posture == posture:
                return status
            if time.monotonic() > deadline:
                message = (
                    f"not in position at posture {posture} within {timeout_s} s "
                    f"(state {status.state.name}, target {status.target_posture})"
                )
                self._health.error("timeouts", message)
                raise DeviceTimeout(self.name, message)
            await asyncio.sleep(self.config.poll_period_s)

    async def move_to(self, posture: int, timeout_s: float) -> RobotStatus:
        await self.start_move(posture)
        return await self.wait_in_position(posture, timeout_s)

    async def _command(self, posture: int, command: RobotCommand) -> RobotStatus:
        async with self._command_lock:
            self._seq = next_seq(self._seq)
            block = CommandBlock(posture, int(command), self._seq, self._station_hb)
            await self._write(COMMAND_ADDRESS, block.to_registers(), f"{command.name} {posture}")
            deadline = time.monotonic() + self.config.ack_timeout_s
            while True:
                status = await self.read_status()
                if status.ack_seq == self._seq:
                    self._raise_alarm(status)
                    return status
                if time.monotonic() > deadline:
                    message = (
                        f"{command.name} seq {self._seq} not acknowledged (ack {status.ack_seq})"
                    )
                    self._health.error("timeouts", message)
                    raise DeviceTimeout(self.name, message)
                await asyncio.sleep(self.config.poll_period_s)

    def _raise_alarm(self, status: RobotStatus) -> None:
        if status.state is RobotState.ALARM:
            self._health.error("device_errors", f"alarm {status.alarm_code}")
            raise DeviceReportedError(
                self.name, str(status.alarm_code), alarm_text(status.alarm_code)
            )

    async def _poll_peer(self) -> None:
        await self.read_status()
