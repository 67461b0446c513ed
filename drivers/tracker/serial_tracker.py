"""Laser tracker driver on the checksummed serial line protocol (docs/protocols.md)."""

from __future__ import annotations

import time
from dataclasses import dataclass

from drivers.errors import StaleData
from drivers.serial_line.device import SerialLineDevice, SerialPortConfig
from drivers.tracker import protocol
from drivers.tracker.interface import TrackerIdentity, TrackerMeasurement, TrackerStatus
from drivers.tracker.protocol import Verb


@dataclass(frozen=True)
class SerialTrackerConfig:
    """port: serial port and link timing; measure_timeout_s: default limit of one measurement
    (measurement time plus reply); initialize_timeout_s: limit of the `IN` command;
    initialize_on_connect: send `IN` during connect when the tracker reports NOT_INITIALISED.
    """

    port: SerialPortConfig
    name: str = "tracker"
    measure_timeout_s: float = 5.0
    initialize_timeout_s: float = 30.0
    initialize_on_connect: bool = True


def _decode_error(fields: list[str]) -> tuple[str, str]:
    reply = protocol.parse_error(fields)
    if reply.code is None:
        return f"E{reply.number}", f"unknown tracker error {reply.number} {reply.name}"
    return str(reply.code), f"{reply.code.description} (code {reply.number})"


class SerialTracker(SerialLineDevice):
    """`LaserTracker` over serial. Requests are serialised (a tracker runs one at a time)."""

    talker = protocol.TALKER

    def __init__(self, config: SerialTrackerConfig) -> None:
        super().__init__(config.name, config.port, _decode_error)
        self.config = config
        self.identity: TrackerIdentity | None = None
        self._last_sequence: int | None = None

    async def _handshake(self) -> None:
        self._last_sequence = None  # the tracker may have restarted: its counter starts over
        self.identity = await self._ask(Verb.IDENTIFY, protocol.parse_identity)
        if self.config.initialize_on_connect:
            status = await self._ask(Verb.STATUS, protocol.parse_status)
            if status.state == "NOT_INITIALISED":
                await self._ask(Verb.INITIALIZE, protocol.parse_initialize)

    async def identify(self) -> TrackerIdentity:
        self.identity = await self._request(
            "identify", Verb.IDENTIFY, protocol.parse_identity, timeout_s=None
        )
        return self.identity

    async def status(self) -> TrackerStatus:
        return await self._request("status", Verb.STATUS, protocol.parse_status, timeout_s=None)

    async def initialize(self) -> None:
        await self._request(
            "initialize",
            Verb.INITIALIZE,
            protocol.parse_initialize,
            timeout_s=self.config.initialize_timeout_s,
        )

    async def measure(self, timeout_s: float | None = None) -> TrackerMeasurement:
        """Measure the SMR once; DeviceReportedError carries a `TrackerErrorCode` as its code."""
        limit = self.config.measure_timeout_s if timeout_s is None else timeout_s
        reply = await self._request("measure", Verb.MEASURE, self._parse_measure, timeout_s=limit)
        return TrackerMeasurement(
            xyz_mm=reply.xyz_mm,
            std_mm=reply.std_mm,
            status=reply.status,
            sequence=reply.sequence,
            device_time_s=reply.device_time_s,
            timestamp_s=time.time(),
        )

    def _parse_measure(self, fields: list[str]) -> protocol.MeasureReply:
        reply = protocol.parse_measure(fields)
        last = self._last_sequence
        if last is not None and reply.sequence <= last:
            raise StaleData(
                self.name, f"measurement count {reply.sequence} not after previous {last}"
            )
        self._last_sequence = reply.sequence
        return reply
