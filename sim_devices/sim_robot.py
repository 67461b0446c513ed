"""Simulated robot controller: Modbus TCP motion server and CAN joint publisher.

The controller owns a table of taught postures (joint angles in degrees). A START moves the
joints from where they are to the posture (smoothstep in joint space, duration from the largest
joint travel at `joint_speed_deg_s` plus `settle_s`, all times multiplied by `time_scale`) and
ends at the taught joints plus Gaussian repeatability noise. The joints it reaches are what its
encoders report on CAN; `on_motion` tells the world model the joint vector at every start,
arrival and stop (the part of repeatability that encoders do not see is the world's business).

Wire formats: docs/protocols.md (the drivers implement the same pages in
`drivers.robot_motion.registers` and `drivers.can_joints.codec`; the sim does not import them).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import struct
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import IntEnum

import can
import numpy as np
from pymodbus.constants import ExcCodes
from pymodbus.simulator import DataType, SimData

from sim_devices.modbus_sim import ModbusSimServer, written_block
from sim_devices.socketcand_server import SocketcandServer

log = logging.getLogger(__name__)

N_AXES = 6

# Wire constants of docs/protocols.md, written out here on purpose: the sim is a
# second implementation of the documented protocol, so it does not import the drivers' codecs.
# CAN (CANopen, little-endian): TPDO1 0x180+node = INT32 position, UINT16 statusword,
# UINT8 cycle, INT8 mode display; heartbeat 0x700+node = NMT state; EMCY 0x080+node.
_TPDO1, _HEARTBEAT, _EMCY = 0x180, 0x700, 0x080
_TPDO_LAYOUT = struct.Struct("<iHBb")
_EMCY_LAYOUT = struct.Struct("<HB5x")
_NMT_OPERATIONAL = 0x05
_MODE_CYCLIC_SYNC_POSITION = 8
_SW_OPERATION_ENABLED = 0x0037  # ready, switched on, enabled, voltage, no quick stop
_SW_FAULT = 0x0018  # fault + voltage enabled
_SW_TARGET_REACHED = 0x0400
# Modbus holding registers.
_COMMAND_ADDRESS, _COMMAND_COUNT = 0, 4  # posture, command, seq, station heartbeat
_STATUS_ADDRESS, _STATUS_COUNT = 10, 6  # state, alarm, current, target, ack seq, heartbeat
_CMD_NONE, _CMD_START, _CMD_RESET = 0, 1, 2
ALARM_POSTURE_NOT_TAUGHT = 10
ALARM_START_WHILE_MOVING = 11
ALARM_STATION_HEARTBEAT_LOST = 20
ALARM_DRIVE_FAULT = 30


class State(IntEnum):
    """Controller state codes of the STATE register."""

    IDLE = 1
    MOVING = 2
    IN_POSITION = 3
    ALARM = 4


FrameSink = Callable[[int, bytes, float], None]
"""Puts one CAN frame (standard id, data, epoch timestamp in s) on the simulated bus."""


def socketcand_sink(server: SocketcandServer, channel: str) -> FrameSink:
    """Frames go to every raw-mode client of `channel` on the sim socketcand server."""

    def send(can_id: int, data: bytes, timestamp_s: float) -> None:
        server.publish(channel, can_id, data, timestamp_s)

    return send


def bus_sink(bus: can.BusABC) -> FrameSink:
    """Frames go to a python-can bus (e.g. `virtual` for in-process tests)."""

    def send(can_id: int, data: bytes, timestamp_s: float) -> None:
        bus.send(
            can.Message(
                arbitration_id=can_id, data=data, is_extended_id=False, timestamp=timestamp_s
            )
        )

    return send


@dataclass(frozen=True)
class SimRobotConfig:
    """postures_deg: posture number (1..65535) -> 6 joint angles in degrees.

    repeatability_deg: 1-sigma per axis of the reached joints around the taught ones.
    station_watchdog_s: during a move the station heartbeat must change within this time
    (not scaled), else alarm 20. counts_per_deg/node_ids: CAN encoder scale and nodes per axis.
    """

    postures_deg: Mapping[int, Sequence[float]]
    initial_deg: Sequence[float] = (0.0,) * N_AXES
    joint_speed_deg_s: float = 60.0
    settle_s: float = 0.2
    time_scale: float = 1.0
    repeatability_deg: float = 0.0005
    seed: int | None = None
    station_watchdog_s: float = 1.0
    controller_cycle_s: float = 0.01
    modbus_device_id: int = 1
    node_ids: tuple[int, ...] = (1, 2, 3, 4, 5, 6)
    counts_per_deg: tuple[float, ...] = (1000.0,) * N_AXES
    can_rate_hz: float = 250.0
    can_heartbeat_period_s: float = 0.1
    name: str = "sim_robot"

    def __post_init__(self) -> None:
        for number, joints in self.postures_deg.items():
            if not isinstance(number, int) or not 1 <= number <= 0xFFFF:
                raise ValueError(f"postures_deg: posture number {number!r} is not an int 1..65535")
            if len(joints) != N_AXES or not all(math.isfinite(q) for q in joints):
                raise ValueError(f"postures_deg[{number}]: expected {N_AXES} finite angles")
        if len(self.initial_deg) != N_AXES:
            raise ValueError(f"initial_deg: expected {N_AXES} angles")
        if len(self.node_ids) != N_AXES or len(self.counts_per_deg) != N_AXES:
            raise ValueError(f"node_ids, counts_per_deg: expected {N_AXES} entries each")
        for key in (
            "joint_speed_deg_s",
            "time_scale",
            "station_watchdog_s",
            "controller_cycle_s",
            "can_rate_hz",
            "can_heartbeat_period_s",
        ):
            if not getattr(self, key) > 0:
                raise ValueError(f"{key}: must be > 0, got {getattr(self, key)!r}")
        if self.settle_s < 0 or self.repeatability_deg < 0:
            raise ValueError("settle_s, repeatability_deg: must be >= 0")


@dataclass(frozen=True)
class MotionEvent:
    """kind: "start", "arrived" or "stopped" (alarm); q_rad: true joints (6,) at that moment
    ("start": the joints the move will end at); t_mono_s: time.monotonic() of the event."""

    kind: str
    posture: int
    q_rad: np.ndarray
    t_mono_s: float


@dataclass
class RobotMotionLogic:
    """Controller state machine and joint trajectory; every method takes `now` (monotonic s)."""

    config: SimRobotConfig
    rng: np.random.Generator
    state: State = State.IDLE
    alarm_code: int = 0
    current_posture: int = 0
    target_posture: int = 0
    ack_seq: int = 0
    q_from_deg: np.ndarray = field(default_factory=lambda: np.zeros(N_AXES))
    q_to_deg: np.ndarray = field(default_factory=lambda: np.zeros(N_AXES))
    t_start: float = 0.0
    t_move_end: float = 0.0
    t_end: float = 0.0
    station_hb: int | None = None
    station_hb_changed: float = 0.0
    drive_faults: dict[int, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.q_from_deg = np.asarray(self.config.initial_deg, dtype=float).copy()
        self.q_to_deg = self.q_from_deg.copy()

    def joints_deg(self, now: float) -> np.ndarray:
        if self.state is not State.MOVING or now >= self.t_move_end:
            return self.q_to_deg.copy()
        u = max(0.0, (now - self.t_start) / (self.t_move_end - self.t_start))
        s = u * u * (3.0 - 2.0 * u)
        return self.q_from_deg + s * (self.q_to_deg - self.q_from_deg)

    def status_registers(self, controller_hb: int) -> list[int]:
        """The status block, registers 10..15."""
        return [
            int(self.state),
            self.alarm_code,
            self.current_posture,
            self.target_posture,
            self.ack_seq,
            controller_hb,
        ]

    def station_heartbeat(self, value: int, now: float) -> None:
        if value != self.station_hb:
            self.station_hb = value
            self.station_hb_changed = now

    def command(self, posture: int, command: int, seq: int, now: float) -> list[MotionEvent]:
        events = self.update(now)
        self.ack_seq = seq
        if command == _CMD_RESET:
            if self.state is State.ALARM:
                self.state, self.alarm_code = State.IDLE, 0
                self.drive_faults.clear()
        elif command == _CMD_START and self.state is not State.ALARM:
            if self.state is State.MOVING:
                events += self.raise_alarm(ALARM_START_WHILE_MOVING, now)
            elif posture not in self.config.postures_deg:
                events += self.raise_alarm(ALARM_POSTURE_NOT_TAUGHT, now)
            else:
                events.append(self._start(posture, now))
        return events

    def _start(self, posture: int, now: float) -> MotionEvent:
        cfg = self.config
        self.q_from_deg = self.joints_deg(now)
        taught = np.asarray(cfg.postures_deg[posture], dtype=float)
        self.q_to_deg = taught + self.rng.normal(0.0, cfg.repeatability_deg, N_AXES)
        travel_deg = float(np.max(np.abs(self.q_to_deg - self.q_from_deg)))
        self.t_start = now
        self.t_move_end = now + travel_deg / cfg.joint_speed_deg_s * cfg.time_scale
        self.t_end = self.t_move_end + cfg.settle_s * cfg.time_scale
        self.state, self.current_posture, self.target_posture = State.MOVING, 0, posture
        self.station_hb_changed = now  # the watchdog counts from the start of the move
        return MotionEvent("start", posture, np.radians(self.q_to_deg), now)

    def raise_alarm(self, code: int, now: float) -> list[MotionEvent]:
        events = []
        if self.state is State.MOVING:
            self.q_to_deg = self.joints_deg(now)
            events.append(
                MotionEvent("stopped", self.target_posture, np.radians(self.q_to_deg), now)
            )
        self.state, self.alarm_code, self.current_posture = State.ALARM, code, 0
        return events

    def update(self, now: float) -> list[MotionEvent]:
        """Advance time: arrival, station watchdog."""
        if self.state is not State.MOVING:
            return []
        if now - self.station_hb_changed > self.config.station_watchdog_s:
            return self.raise_alarm(ALARM_STATION_HEARTBEAT_LOST, now)
        if now >= self.t_end:
            self.state, self.current_posture = State.IN_POSITION, self.target_posture
            return [MotionEvent("arrived", self.target_posture, np.radians(self.q_to_deg), now)]
        return []


class SimRobotController:
    """The simulated controller: Modbus TCP motion server + CAN joint publisher.

    `can_sink` receives the CAN frames (see `socketcand_sink`, `bus_sink`); None: no CAN.
    `on_motion` is called on the event loop with every MotionEvent. Modbus listens on
    host:modbus_port (0: a free port, see `modbus_port` after start).
    """

    def __init__(
        self,
        config: SimRobotConfig,
        can_sink: FrameSink | None = None,
        on_motion: Callable[[MotionEvent], None] | None = None,
        host: str = "127.0.0.1",
        modbus_port: int = 0,
    ) -> None:
        self.config = config
        self.logic = RobotMotionLogic(config, np.random.default_rng(config.seed))
        self.can_sink = can_sink
        self.on_motion = on_motion
        self.controller_hb = 0
        self.can_silent = False
        self.can_stale = False
        self.cycle_frozen = False
        self.can_cycles = 0
        self.can_overruns = 0
        self._emcy_pending: list[tuple[int, int, int]] = []  # node, code, register
        self._tasks: list[asyncio.Task[None]] = []
        self.modbus = ModbusSimServer(
            config.name,
            [
                SimData(_COMMAND_ADDRESS, count=_COMMAND_COUNT, datatype=DataType.REGISTERS),
                SimData(
                    _STATUS_ADDRESS, count=_STATUS_COUNT, datatype=DataType.REGISTERS, readonly=True
                ),
            ],
            self._modbus_action,
            device_id=config.modbus_device_id,
            host=host,
            port=modbus_port,
        )

    # ---------------------------------------------------------------- lifecycle
    async def start(self) -> None:
        await self.modbus.start()
        loop = asyncio.get_running_loop()
        self._tasks = [loop.create_task(self._controller_cycle())]
        if self.can_sink is not None:
            self._tasks.append(loop.create_task(self._publish_can()))

    async def stop(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._tasks = []
        await self.modbus.stop()

    @property
    def modbus_port(self) -> int:
        return self.modbus.port

    def joints_rad(self) -> np.ndarray:
        """True joint vector now (6,), radians."""
        return np.radians(self.logic.joints_deg(time.monotonic()))

    # ---------------------------------------------------------------- faults
    def set_cycle_frozen(self, frozen: bool) -> None:
        """Fault: the controller cycle stops (its heartbeat freezes, a move never finishes);
        Modbus keeps answering with the status registers as they were, and a command written
        meanwhile is not taken (the station heartbeat is still seen)."""
        self.cycle_frozen = frozen

    def set_can_silent(self, silent: bool) -> None:
        """Fault: no CAN frames at all while set."""
        self.can_silent = silent

    def set_can_stale(self, stale: bool) -> None:
        """Fault: the TPDOs keep coming but repeat the last sample (positions, statusword and
        cycle counter frozen, as a drive whose PDO mapping stopped updating)."""
        self.can_stale = stale

    def inject_alarm(self, code: int) -> None:
        """Fault: controller alarm `code` now (stops a move)."""
        self._emit(self.logic.raise_alarm(code, time.monotonic()))

    def inject_drive_fault(self, axis: int, emcy_code: int) -> None:
        """Fault: drive of `axis` (1..6) faults: statusword fault bit, EMCY, alarm 30."""
        if not 1 <= axis <= N_AXES:
            raise ValueError(f"axis: {axis} outside 1..{N_AXES}")
        self.logic.drive_faults[axis] = emcy_code
        self._emcy_pending.append((self.config.node_ids[axis - 1], emcy_code, 0x01))
        self._emit(self.logic.raise_alarm(ALARM_DRIVE_FAULT, time.monotonic()))

    # ---------------------------------------------------------------- internals
    def _emit(self, events: list[MotionEvent]) -> None:
        for event in events:
            log.debug("%s: %s posture %d", self.config.name, event.kind, event.posture)
            if self.on_motion is not None:
                self.on_motion(event)

    async def _controller_cycle(self) -> None:
        while True:
            await asyncio.sleep(self.config.controller_cycle_s)
            if self.cycle_frozen:
                continue
            self.controller_hb = (self.controller_hb + 1) & 0xFFFF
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
                registers, start_address, _COMMAND_ADDRESS, _COMMAND_COUNT, address, set_values
            )
            posture, command, seq, station_hb = block
            if command not in (_CMD_NONE, _CMD_START, _CMD_RESET):
                return ExcCodes.ILLEGAL_VALUE
            if address <= _COMMAND_ADDRESS + 3 < address + count:
                self.logic.station_heartbeat(station_hb, now)
            if self.cycle_frozen:
                return None
            command_offset = _COMMAND_ADDRESS + 1 - address
            if 0 <= command_offset < count and command != _CMD_NONE:
                faulted = set(self.logic.drive_faults)
                self._emit(self.logic.command(posture, command, seq, now))
                set_values[command_offset] = _CMD_NONE  # consumed
                for axis in faulted - set(self.logic.drive_faults):  # reset: EMCY "no error"
                    self._emcy_pending.append((self.config.node_ids[axis - 1], 0, 0))
        elif self.cycle_frozen:
            return None
        else:
            self._emit(self.logic.update(now))
        base = _STATUS_ADDRESS - start_address
        registers[base : base + _STATUS_COUNT] = self.logic.status_registers(self.controller_hb)
        return None

    async def _publish_can(self) -> None:
        cfg = self.config
        assert self.can_sink is not None
        loop = asyncio.get_running_loop()
        period_s = 1.0 / cfg.can_rate_hz
        next_t = loop.time()
        next_hb_t = next_t
        cycle = 0
        stale_tpdos: list[tuple[int, bytes]] = []  # the last sample, repeated while stale
        while True:
            next_t += period_s
            delay = next_t - loop.time()
            if delay < -period_s:  # fell behind by more than a cycle: skip ahead
                self.can_overruns += 1
                next_t = loop.time()
                delay = 0.0
            await asyncio.sleep(max(delay, 0.0))
            if self.can_silent:
                continue
            stamp = time.time()
            for node, code, error_register in self._emcy_pending:
                self.can_sink(_EMCY + node, _EMCY_LAYOUT.pack(code, error_register), stamp)
            self._emcy_pending.clear()
            if self.can_stale and stale_tpdos:
                for can_id, data in stale_tpdos:
                    self.can_sink(can_id, data, stamp)
                continue
            q_deg = self.logic.joints_deg(time.monotonic())
            settled = self.logic.state is not State.MOVING
            stale_tpdos = []
            for axis in range(N_AXES):
                if axis + 1 in self.logic.drive_faults:
                    statusword = _SW_FAULT
                else:
                    statusword = _SW_OPERATION_ENABLED | (_SW_TARGET_REACHED if settled else 0)
                counts = round(q_deg[axis] * cfg.counts_per_deg[axis])
                data = _TPDO_LAYOUT.pack(counts, statusword, cycle, _MODE_CYCLIC_SYNC_POSITION)
                self.can_sink(_TPDO1 + cfg.node_ids[axis], data, stamp)
                stale_tpdos.append((_TPDO1 + cfg.node_ids[axis], data))
            cycle = (cycle + 1) & 0xFF
            self.can_cycles += 1
            if loop.time() >= next_hb_t:
                next_hb_t += cfg.can_heartbeat_period_s
                for node in cfg.node_ids:
                    self.can_sink(_HEARTBEAT + node, bytes([_NMT_OPERATIONAL]), stamp)
