"""Robot motion over Modbus TCP: select a posture, start, follow the status (register map in
`drivers.robot_motion.registers`). An alarm raises DeviceReportedError with the alarm code.

Polling: a Modbus request costs the station far more CPU (mostly the kernel's send on the
wire) than its payload, so `move_to` reads no more status than it needs. The status that
acknowledges START is the first look at the move; the next read waits a poll period, or, for a
move it has made before (same posture it started from, same target: a PTP move of the
controller repeats its timing), until shortly before the move's last duration, then it polls
every period. A move faster than the last one of its kind is seen at most `early_fraction`'s
share of that duration late, once; the duration is then updated."""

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
    to echo a command's sequence number; poll_period_s: status polling while waiting;
    early_fraction: a repeated move's first poll comes this fraction of its last duration (less
    a poll period) after its start (0: poll every period from the start)."""

    modbus: ModbusTcpConfig
    name: str = "robot_motion"
    ack_timeout_s: float = 1.0
    poll_period_s: float = 0.02
    early_fraction: float = 0.9

    def __post_init__(self) -> None:
        for key in ("ack_timeout_s", "poll_period_s"):
            if not getattr(self, key) > 0:
                raise ValueError(f"{key}: must be > 0, got {getattr(self, key)!r}")
        if not 0 <= self.early_fraction < 1:
            raise ValueError(f"early_fraction: must be in [0, 1), got {self.early_fraction!r}")


class ModbusRobotMotion(ModbusTcpDevice):
    """`RobotMotion` over Modbus TCP. One command at a time (a lock serialises them)."""

    station_heartbeat_address = STATION_HB_ADDRESS

    def __init__(self, config: RobotMotionConfig) -> None:
        super().__init__(config.name, config.modbus)
        self.config = config
        self._seq = 0
        self._command_lock = asyncio.Lock()
        self._at = 0  # posture the robot last arrived at through move_to (0: not known)
        # (from posture, to posture) -> seconds from START to in position, last time
        self._durations: dict[tuple[int, int], float] = {}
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
        self._at = 0  # where it stands is known again once move_to sees it arrive
        return await self._command(posture, RobotCommand.START)

    async def reset_alarm(self) -> RobotStatus:
        return await self._command(0, RobotCommand.RESET)

    async def wait_in_position(self, posture: int, timeout_s: float) -> RobotStatus:
        """Poll until in position at `posture`; DeviceTimeout after timeout_s, alarm -> error."""
        return await self._follow(posture, time.monotonic() + timeout_s, timeout_s)

    async def move_to(self, posture: int, timeout_s: float) -> RobotStatus:
        t0 = time.monotonic()
        key = (self._at, posture)
        ack = await self.start_move(posture)
        last = self._durations.get(key)
        first_s = self.config.poll_period_s
        if last is not None and key[0]:
            first_s = max(first_s, self.config.early_fraction * last - first_s)
        status = await self._follow(posture, t0 + timeout_s, timeout_s, ack, t0 + first_s)
        self._durations[key] = time.monotonic() - t0
        self._at = posture
        return status

    async def _follow(
        self,
        posture: int,
        deadline: float,
        timeout_s: float,
        status: RobotStatus | None = None,
        first_poll: float | None = None,
    ) -> RobotStatus:
        """Until in position at `posture` (monotonic `deadline`): `status` is a first look
        already read (none: read one now), `first_poll` the monotonic time of the next read
        (none: a poll period after it)."""
        while True:
            if status is not None:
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
                wake = time.monotonic() + self.config.poll_period_s
                if first_poll is not None:
                    wake, first_poll = min(first_poll, deadline), None
                await asyncio.sleep(max(0.0, wake - time.monotonic()))
            status = await self.read_status()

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
