"""Simulated laser tracker: serves the tracker line protocol from an injected world.

The world gives the true-plus-noise SMR position (`TrackerWorld.measure_smr`); this device only
adds protocol, state (initialisation, warm-up, busy), timing and the faults switched on in
`faults`. Replies are composed here from docs/protocols.md, not with the driver's codec.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from sim_devices.pty_serial import SimSerialPort

TALKER = "TK"
ERRORS = {
    "NOT_INITIALISED": 101,
    "NOT_WARMED_UP": 102,
    "NOT_STABLE": 103,
    "BEAM_BROKEN": 104,
    "OUT_OF_RANGE": 105,
    "METEO_INVALID": 106,
    "BUSY": 107,
    "UNKNOWN_COMMAND": 201,
    "BAD_REQUEST": 202,
}


class BeamBlocked(Exception):
    """Raised by the world when no SMR is in the beam (blocked line of sight, empty nest)."""


class TargetNotStable(Exception):
    """Raised by the world when the SMR moves during the measurement (robot still settling)."""


class TrackerWorld(Protocol):
    def measure_smr(self) -> np.ndarray:
        """SMR centre in the tracker frame T, mm, (3,), instrument noise included."""
        ...


@dataclass
class SimTrackerFaults:
    """Switches; each may be flipped while the device runs."""

    beam_broken: bool = False
    not_stable: bool = False
    not_warmed_up: bool = False
    meteo_invalid: bool = False
    busy: bool = False  # answer BUSY to every measurement (e.g. running a self-compensation)
    silent: bool = False  # read commands, answer nothing
    corrupt_checksum: bool = False  # every reply with a wrong checksum
    garbage: bytes = b""  # raw bytes sent before every reply
    repeat_count: bool = False  # do not advance the measurement counter (a stale buffer)


@dataclass
class SimTrackerConfig:
    """Durations are device seconds, multiplied by time_scale (0.01 runs 100x faster).

    std_a_mm + std_b_mm_per_m * distance_m is the 1-sigma the tracker reports per axis (half of
    a datasheet MPE of +-(15 um + 6 um/m)); the noise itself comes from the world.
    """

    vendor: str = "SimMetrology"
    model: str = "SIM-AT960"
    serial: str = "T0001"
    firmware: str = "1.0.0"
    measure_time_s: float = 0.5
    initialize_time_s: float = 2.0
    warmup_s: float = 0.0
    start_initialised: bool = False
    time_scale: float = 1.0
    range_min_mm: float = 200.0
    range_max_mm: float = 80_000.0
    std_a_mm: float = 0.0075
    std_b_mm_per_m: float = 0.003
    air_temperature_degc: float = 20.0
    air_pressure_hpa: float = 1013.25
    humidity_pct: float = 45.0


@dataclass
class SimTrackerCounters:
    commands: int = 0
    measurements: int = 0
    errors: dict[str, int] = field(default_factory=dict)


class SimTracker:
    """A `LineDevice` for `SimSerialPort`; see `serve()` for the one-line set-up.

    stated_std_mm(xyz_t_mm) -> 1-sigma per axis replaces the config's linear model of the std
    the tracker states (pass the world's own model so statement and noise agree).
    """

    def __init__(
        self,
        world: TrackerWorld,
        config: SimTrackerConfig | None = None,
        stated_std_mm: Callable[[np.ndarray], float] | None = None,
    ) -> None:
        self.world = world
        self.stated_std_mm = stated_std_mm
        self.config = config or SimTrackerConfig()
        self.faults = SimTrackerFaults()
        self.counters = SimTrackerCounters()
        self._port: SimSerialPort | None = None
        self._power_on = time.monotonic()
        self._initialised = self.config.start_initialised
        self._busy_until = 0.0
        self._measure_count = 0
        self._beam_locked = True
        self._tasks: set[asyncio.Task[None]] = set()

    # -- LineDevice ----------------------------------------------------------------------------
    def attach(self, port: SimSerialPort) -> None:
        self._port = port

    def detach(self) -> None:
        for task in self._tasks:
            task.cancel()
        self._tasks.clear()
        self._port = None

    def on_line(self, payload: str) -> None:
        self.counters.commands += 1
        if self.faults.silent:
            return
        fields = payload.split(",")
        if len(fields) < 3 or fields[0] != TALKER or not fields[2].isdigit():
            return  # not addressed to a tracker or no sequence number: nothing to answer
        verb, seq = fields[1], fields[2]
        if time.monotonic() < self._busy_until:
            self._error(seq, "BUSY")
            return
        handler = {
            "ID": self._identify,
            "ST": self._status,
            "IN": self._initialize,
            "MS": self._measure,
        }.get(verb)
        if handler is None:
            self._error(seq, "UNKNOWN_COMMAND")
        elif len(fields) != 3:
            self._error(seq, "BAD_REQUEST")
        else:
            handler(seq)

    # -- commands ------------------------------------------------------------------------------
    def _scaled(self, seconds: float) -> float:
        return seconds * self.config.time_scale

    def _warmup_remaining_s(self) -> float:
        elapsed = time.monotonic() - self._power_on
        return max(0.0, self._scaled(self.config.warmup_s) - elapsed)

    def _identify(self, seq: str) -> None:
        c = self.config
        self._reply(f"{TALKER},ID,{seq},{c.vendor},{c.model},{c.serial},{c.firmware}")

    def _status(self, seq: str) -> None:
        c = self.config
        if not self._initialised:
            state = "NOT_INITIALISED"
        elif self._warmup_remaining_s() > 0 or self.faults.not_warmed_up:
            state = "WARMING_UP"
        else:
            state = "READY"
        beam = "BROKEN" if self.faults.beam_broken or not self._beam_locked else "LOCKED"
        meteo = "INVALID" if self.faults.meteo_invalid else "OK"
        self._reply(
            f"{TALKER},ST,{seq},{state},{self._warmup_remaining_s():.1f},{beam},{meteo},"
            f"{c.air_temperature_degc:.2f},{c.air_pressure_hpa:.2f},{c.humidity_pct:.1f}"
        )

    def _initialize(self, seq: str) -> None:
        duration = self._scaled(self.config.initialize_time_s)
        self._busy_until = time.monotonic() + duration

        async def run() -> None:
            await asyncio.sleep(duration)
            self._initialised = True
            self._reply(f"{TALKER},IN,{seq},OK")

        self._spawn(run())

    def _measure(self, seq: str) -> None:
        if self.faults.busy:
            self._error(seq, "BUSY")
            return
        if not self._initialised:
            self._error(seq, "NOT_INITIALISED")
            return
        if self._warmup_remaining_s() > 0 or self.faults.not_warmed_up:
            self._error(seq, "NOT_WARMED_UP")
            return
        if self.faults.meteo_invalid:
            self._error(seq, "METEO_INVALID")
            return
        duration = self._scaled(self.config.measure_time_s)
        self._busy_until = time.monotonic() + duration
        self._spawn(self._measure_after(seq, duration))

    async def _measure_after(self, seq: str, duration: float) -> None:
        await asyncio.sleep(duration)
        if self.faults.beam_broken:
            self._beam_locked = False
            self._error(seq, "BEAM_BROKEN")
            return
        if self.faults.not_stable:
            self._error(seq, "NOT_STABLE")
            return
        try:
            xyz = np.asarray(self.world.measure_smr(), dtype=float).reshape(3)
        except BeamBlocked:
            self._beam_locked = False
            self._error(seq, "BEAM_BROKEN")
            return
        except TargetNotStable:
            self._error(seq, "NOT_STABLE")
            return
        self._beam_locked = True
        distance_mm = float(np.linalg.norm(xyz))
        c = self.config
        if not c.range_min_mm <= distance_mm <= c.range_max_mm:
            self._error(seq, "OUT_OF_RANGE")
            return
        if self.stated_std_mm is not None:
            std = float(self.stated_std_mm(xyz))
        else:
            std = c.std_a_mm + c.std_b_mm_per_m * distance_mm / 1000.0
        if not self.faults.repeat_count:
            self._measure_count += 1
        self.counters.measurements += 1
        t = time.monotonic() - self._power_on
        self._reply(
            f"{TALKER},MS,{seq},{self._measure_count},{xyz[0]:.4f},{xyz[1]:.4f},{xyz[2]:.4f},"
            f"{std:.4f},{std:.4f},{std:.4f},OK,{t:.6f}"
        )

    # -- output --------------------------------------------------------------------------------
    def _error(self, seq: str, name: str) -> None:
        self.counters.errors[name] = self.counters.errors.get(name, 0) + 1
        self._reply(f"{TALKER},ER,{seq},{ERRORS[name]},{name}")

    def _reply(self, payload: str) -> None:
        port = self._port
        if port is None or self.faults.silent:
            return
        if self.faults.garbage:
            port.send_raw(self.faults.garbage)
        port.send_line(payload, corrupt=self.faults.corrupt_checksum)

    def _spawn(self, coro: object) -> None:
        task = asyncio.get_running_loop().create_task(coro)  # type: ignore[arg-type]
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)


async def serve(
    world: TrackerWorld,
    config: SimTrackerConfig | None = None,
    mode: str = "pty",
    port: int = 0,
    link_path: str | None = None,
    stated_std_mm: Callable[[np.ndarray], float] | None = None,
) -> tuple[SimTracker, SimSerialPort]:
    """Start a sim tracker on a pty (or TCP); the driver opens `port.url`."""
    device = SimTracker(world, config, stated_std_mm)
    serial_port = SimSerialPort(device, mode=mode, port=port, link_path=link_path)  # type: ignore[arg-type]
    await serial_port.start()
    return device, serial_port
