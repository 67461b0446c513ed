"""One exception type per failure kind, shared by every driver.

A caller catches `DeviceError` to handle any device failure, or one subclass to handle one kind.
Every error names the device it came from.
"""

from __future__ import annotations


class DeviceError(Exception):
    """Base of every driver failure; `device` names the device instance (e.g. "tracker")."""

    def __init__(self, device: str, message: str) -> None:
        super().__init__(f"{device}: {message}")
        self.device = device


class DeviceTimeout(DeviceError):
    """The device did not answer within the configured timeout."""


class ProtocolError(DeviceError):
    """A reply could not be parsed: bad framing, bad checksum, unexpected content."""


class DeviceReportedError(DeviceError):
    """The device answered with an error of its own; `code` is its error code or name."""

    def __init__(self, device: str, code: str, message: str) -> None:
        super().__init__(device, f"device error {code}: {message}")
        self.code = code


class Disconnected(DeviceError):
    """The transport is closed or was lost; the driver may reconnect."""


class StaleData(DeviceError):
    """The latest data is older than the configured age limit."""
