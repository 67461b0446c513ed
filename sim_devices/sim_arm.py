"""Simulated measuring arm: serves the arm line protocol, points from an injected source.

The sim operator (a test or station-sim) tells the arm what is probed by setting `source` or
passing one to `probe()`; the source gives probe-ball centres in the arm frame A with the noise
of the world. This device adds protocol, point timing, button events and faults only. Messages
are composed from docs/protocols.md, not with the driver's codec.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from sim_devices.pty_serial import SimSerialPort

TALKER = "AR"
ERRORS = {"UNKNOWN_PROBE": 301, "UNKNOWN_COMMAND": 201, "BAD_REQUEST": 202}


class ProbePointSource(Protocol):
    def next_points(self, n: int, probe_radius_mm: float) -> np.ndarray:
        """n probe-ball centres (n, 3) in A, mm, for a ball of that radius touching the artefact."""
        ...


@dataclass
class SimArmFaults:
    silent: bool = False  # read commands, answer nothing (the stream still runs)
    corrupt_checksum: bool = False  # every message with a wrong checksum
    garbage: bytes = b""  # raw bytes before every message
    lose_points: int = 0  # the next n points are counted but never sent


@dataclass
class SimArmConfig:
    """probes: name -> ball radius in mm; point_interval_s: time between two probed points
    (device seconds, multiplied by time_scale)."""

    vendor: str = "SimMetrology"
    model: str = "SIM-ARM7"
    serial: str = "A0001"
    firmware: str = "2.3.1"
    probes: dict[str, float] = field(default_factory=lambda: {"BALL6": 3.0, "BALL3": 1.5})
    probe: str = "BALL6"
    point_interval_s: float = 0.3
    time_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.probe not in self.probes:
            raise ValueError(f"probe: {self.probe!r} not in probes {sorted(self.probes)}")


class SimArm:
    """A `LineDevice` for `SimSerialPort` with operator actions `probe()` and `press_button()`."""

    def __init__(self, source: ProbePointSource | None, config: SimArmConfig | None = None) -> None:
        self.source = source
        self.config = config or SimArmConfig()
        self.faults = SimArmFaults()
        self.probe_name = self.config.probe
        self.commands = 0
        self._port: SimSerialPort | None = None
        self._power_on = time.monotonic()
        self._point_count = 0
        self._button_count = 0

    @property
    def probe_radius_mm(self) -> float:
        return self.config.probes[self.probe_name]

    # -- LineDevice ----------------------------------------------------------------------------
    def attach(self, port: SimSerialPort) -> None:
        self._port = port

    def detach(self) -> None:
        self._port = None

    def on_line(self, payload: str) -> None:
        self.commands += 1
        if self.faults.silent:
            return
        fields = payload.split(",")
        if len(fields) < 3 or fields[0] != TALKER or not fields[2].isdigit():
            return
        verb, seq, args = fields[1], fields[2], fields[3:]
        c = self.config
        if verb == "ID" and not args:
            self._send(f"{TALKER},ID,{seq},{c.vendor},{c.model},{c.serial},{c.firmware}")
        elif verb == "PQ" and not args:
            self._send(f"{TALKER},PQ,{seq},{self.probe_name},{self.probe_radius_mm:.4f}")
        elif verb == "PS" and len(args) == 1:
            if args[0] not in c.probes:
                self._error(seq, "UNKNOWN_PROBE")
                return
            self.probe_name = args[0]
            self._send(f"{TALKER},PS,{seq},{self.probe_name},{self.probe_radius_mm:.4f}")
        elif verb in ("ID", "PQ", "PS"):
            self._error(seq, "BAD_REQUEST")
        else:
            self._error(seq, "UNKNOWN_COMMAND")

    # -- operator actions ----------------------------------------------------------------------
    async def probe(self, n: int, source: ProbePointSource | None = None) -> np.ndarray:
        """Probe n points (front button held), one per point interval; returns what was sent
        (n, 3), including points the `lose_points` fault swallowed."""
        src = source or self.source
        if src is None:
            raise ValueError("source: no probe point source set for the sim arm")
        points = np.asarray(src.next_points(n, self.probe_radius_mm), dtype=float)
        if points.shape != (n, 3):
            raise ValueError(f"source.next_points: expected shape ({n}, 3), got {points.shape}")
        interval = self.config.point_interval_s * self.config.time_scale
        for p in points:
            await asyncio.sleep(interval)
            self._point_count += 1
            if self.faults.lose_points > 0:
                self.faults.lose_points -= 1
                continue
            self._send(
                f"{TALKER},PT,{self._point_count},{p[0]:.4f},{p[1]:.4f},{p[2]:.4f},"
                f"{self.probe_radius_mm:.4f},1,{self._now():.6f}"
            )
        return points

    def press_button(self, button: int) -> None:
        """Press and release a button (e.g. 2 = 'done' at the end of a point group)."""
        for state in ("DOWN", "UP"):
            self._button_count += 1
            self._send(f"{TALKER},BT,{self._button_count},{button},{state},{self._now():.6f}")

    # -- output --------------------------------------------------------------------------------
    def _now(self) -> float:
        return time.monotonic() - self._power_on

    def _error(self, seq: str, name: str) -> None:
        self._send(f"{TALKER},ER,{seq},{ERRORS[name]},{name}")

    def _send(self, payload: str) -> None:
        port = self._port
        if port is None:
            return
        if self.faults.garbage:
            port.send_raw(self.faults.garbage)
        port.send_line(payload, corrupt=self.faults.corrupt_checksum)


async def serve(
    source: ProbePointSource | None,
    config: SimArmConfig | None = None,
    mode: str = "pty",
    port: int = 0,
    link_path: str | None = None,
) -> tuple[SimArm, SimSerialPort]:
    """Start a sim arm on a pty (or TCP); the driver opens `port.url`."""
    device = SimArm(source, config)
    serial_port = SimSerialPort(device, mode=mode, port=port, link_path=link_path)  # type: ignore[arg-type]
    await serial_port.start()
    return device, serial_port
