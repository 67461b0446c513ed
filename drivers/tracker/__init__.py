"""Laser tracker: interface, serial line protocol codec and the serial driver."""

from drivers.tracker.interface import (
    LaserTracker,
    TrackerIdentity,
    TrackerMeasurement,
    TrackerStatus,
)
from drivers.tracker.protocol import TrackerErrorCode
from drivers.tracker.serial_tracker import SerialTracker, SerialTrackerConfig

__all__ = [
    "LaserTracker",
    "SerialTracker",
    "SerialTrackerConfig",
    "TrackerErrorCode",
    "TrackerIdentity",
    "TrackerMeasurement",
    "TrackerStatus",
]
