"""Riding out a short outage of a device link: wait for the reconnect, bounded by a window.

A step that meets a lost link waits on the drivers' reconnect events (`wait_connected`) rather
than spending its retries while the link is down. The window (`[cycle] outage_ride_through_s`)
is counted from the moment the outage was first met, so a link that stays down costs one
window, not one window per posture.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable, Sequence
from typing import TypeVar

from drivers.device import Device
from drivers.errors import DeviceError, DeviceTimeout, Disconnected

T = TypeVar("T")


class Outage:
    """The outage of one group of devices (a robot's motion, joints and camera; the PLC)."""

    def __init__(self, devices: Sequence[Device], window_s: float) -> None:
        self.devices = list(devices)
        self.window_s = window_s
        self.since: float | None = None  # time.monotonic() when the outage was first met
        self.waited_s = 0.0  # total time spent waiting for reconnects (for the log and tests)

    def down(self) -> list[str]:
        return [d.name for d in self.devices if not d.connected]

    async def ride_out(self) -> list[str]:
        """Wait until every device is connected, for what is left of the window; returns the
        devices still down (empty: all up). Never raises."""
        if not self.down():
            self.since = None
            return []
        now = time.monotonic()
        if self.since is None:
            self.since = now
        left = self.since + self.window_s - now
        if left > 0:
            t0 = now
            try:
                async with asyncio.timeout(left):
                    await asyncio.gather(*(d.wait_connected(left) for d in self.devices))
            except (TimeoutError, DeviceTimeout):
                pass
            self.waited_s += time.monotonic() - t0
        gone = self.down()
        if not gone:
            self.since = None
        return gone


async def through_outage(outage: Outage, what: str, step: Callable[[], Awaitable[T]]) -> T:
    """Run `step` (idempotent: a state write, a result write, a poll) and run it again after
    a lost link that came back within the window. A failure that left the link up (a fault
    code, a protocol error) is raised as it is; a link not back within the window raises
    Disconnected naming `what` and the window."""
    while True:
        try:
            return await step()
        except DeviceError as exc:
            if not outage.down():
                raise
            gone = await outage.ride_out()
            if gone:
                raise Disconnected(
                    exc.device,
                    f"{what}: link not back within {outage.window_s:g} s ({exc})",
                ) from exc
