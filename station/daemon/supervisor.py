"""The supervisor: the devices (connect, reconnect in the background), their health snapshot,
the outbox of committed results, and the systemd watchdog.

Devices that do not answer at start are retried every RECONNECT_PERIOD_S (those that reconnect
by themselves, `Device.reconnecting`, are left to it). The health snapshot is rebuilt every
DEVICE_HEALTH_REFRESH_S, and with it the faults the line PLC and the robot controllers latch
(`LatchedFaults`): an idle station that sees one goes to FAULT naming it, at start (the PLC
driver reads the fault register as part of connecting) and after every reconnect.
The outbox publishes every result the store holds as pending (after a commit, and every
OUTBOX_PERIOD_S); one that cannot be published stays pending. A put made while the Zenoh
session has no router is dropped without an error, so the outbox publishes only while the
session is linked (checked every LINK_CHECK_S), and when it sees the link lost it puts back
in the outbox what it published in the LINK_DOUBT_S before (those puts may have gone down with
the router): after the reconnect they are published again, with the same result id, which
subscribers use to drop a repeat.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from drivers.device import Device
from drivers.errors import DeviceError
from drivers.plc.interface import LinePlc
from drivers.robot_motion.interface import RobotMotion
from station.api.keys import StationKeys
from station.api.models import State
from station.calibration.procedure import jsonable
from station.clock import utc_now
from station.sdnotify import Notifier
from station.store.results import ResultStore

log = logging.getLogger(__name__)
RECONNECT_PERIOD_S = 2.0
OUTBOX_PERIOD_S = 2.0
LINK_CHECK_S = 0.1  # how often the outbox looks at the session's link to the router
LINK_DOUBT_S = 3.0  # puts this long before a link loss was seen are made again
DEVICE_HEALTH_REFRESH_S = 0.2  # age limit of the device health that `status` reports

Publish = Callable[[str, dict[str, Any]], None]


class LatchedFaults:
    """Faults a device latches, for the station's state (docs/RELIABILITY.md, "Latched
    faults: the line PLC and the robot alarms").

    The line PLC latches its fault (e.g. 20: the station heartbeat stopped while busy, as after
    a crash of the daemon mid-body) until the line clears it; the register map has no way for
    the station to clear it, and it must not: the body in the fixture is the line's to judge.
    A robot controller latches its alarm until a RESET command, which the station sends when
    the operator resets the station. An idle station that sees either goes to FAULT with it as
    the reason; `measure` is refused meanwhile, and `reset` until every fault is cleared.
    """

    def __init__(
        self,
        plc: LinePlc,
        robots: list[RobotMotion],
        to_fault: Callable[[str, tuple[str, ...]], None],
    ) -> None:
        self.plc = plc
        self.robots = robots
        self.to_fault = to_fault

    def reasons(self) -> dict[str, str]:
        """Device name -> its latched fault as a reason (only the devices that have one)."""
        out = {}
        if (fault := self.plc.fault) is not None:
            out[self.plc.name] = (
                f"{self.plc.name}: device error {fault[0]}: {fault[1]} (latched at the line "
                "PLC: cleared there, then reset)"
            )
        for motion in self.robots:
            if (fault := motion.fault) is not None:
                out[motion.name] = (
                    f"{motion.name}: device error {fault[0]}: {fault[1]} (robot alarm: reset "
                    "sends the controller RESET)"
                )
        return out

    def reason(self) -> str | None:
        """Every latched fault in one reason, None when there is none."""
        return "; ".join(self.reasons().values()) or None

    def check(self, state: State) -> str | None:
        """In idle, FAULT for a latched fault; returns the reason (None: no fault)."""
        reasons = self.reasons()
        if not reasons:
            return None
        reason = "; ".join(reasons.values())
        if state is State.IDLE:
            log.error("latched device fault: %s", reason)
            self.to_fault(reason, tuple(reasons))
        return reason

    async def reset(self) -> str | None:
        """RESET to each robot in alarm, a fresh read of a PLC that reported a fault (the line
        may have cleared it since the last heartbeat poll); what is still latched afterwards
        (None: nothing)."""
        if self.plc.fault is not None:
            try:
                await self.plc.read_line()
            except DeviceError as exc:  # the fault as last read stands
                log.warning("%s: reading the PLC block for reset: %s", self.plc.name, exc)
        for motion in self.robots:
            if motion.fault is not None:
                try:
                    await motion.reset_alarm()
                except DeviceError as exc:  # a new alarm on the reply: still latched
                    log.warning("%s: reset of the alarm: %s", motion.name, exc)
        return self.reason()


class Supervisor:
    """Devices, health, outbox and watchdog of one station (see the module docstring)."""

    def __init__(
        self,
        devices: list[Device],
        results: ResultStore,
        keys: StationKeys,
        notifier: Notifier,
        on_health: Callable[[], None],
    ) -> None:
        self.devices = devices
        self.results = results
        self.keys = keys
        self.notifier = notifier
        self.on_health = on_health
        self.health: tuple[str, dict[str, Any]] = ("", {})  # (as of, device -> health)
        self.latched: tuple[LatchedFaults, Callable[[], State]] | None = None  # by the daemon
        self.publish: Publish | None = None
        self.linked: Callable[[], bool] = lambda: True
        self._recent: deque[tuple[float, str]] = deque()  # (monotonic time, result id) put
        self._tasks: list[asyncio.Task[None]] = []

    async def connect_all(self) -> None:
        await asyncio.gather(*(self._connect(d) for d in self.devices))
        self.refresh_health()

    def start(self, publish: Publish, linked: Callable[[], bool]) -> None:
        """Background work on the running loop; results are published with `publish` while
        `linked()` (the session reaches a router or peer)."""
        self.publish, self.linked = publish, linked
        loop = asyncio.get_running_loop()
        self._tasks = [
            loop.create_task(self._reconnect_loop()),
            loop.create_task(self._outbox_loop()),
            loop.create_task(self._health_loop()),
        ]

    async def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        for device in self.devices:
            with contextlib.suppress(Exception):
                await device.close()

    def disconnected(self, names: tuple[str, ...] | None = None) -> list[str]:
        """The devices (of `names`, or all) that are not connected now."""
        return [
            d.name for d in self.devices if (names is None or d.name in names) and not d.connected
        ]

    # --- devices --------------------------------------------------------------------------

    async def _connect(self, device: Device) -> None:
        try:
            await device.connect()
        except (DeviceError, OSError) as exc:
            log.warning("%s: not connected: %s (retrying in the background)", device.name, exc)

    async def _reconnect_loop(self) -> None:
        while True:
            await asyncio.sleep(RECONNECT_PERIOD_S)
            for device in self.devices:
                if not device.connected and not device.reconnecting:
                    await self._connect(device)

    async def _health_loop(self) -> None:
        while True:
            await asyncio.sleep(DEVICE_HEALTH_REFRESH_S)
            try:
                self.refresh_health()
            except Exception:  # a bug here must not freeze the health that status shows
                log.exception("device health refresh failed")

    def watch_latched(self, watch: LatchedFaults, state: Callable[[], State]) -> None:
        """Look at the latched device faults with every health refresh (`state`: the
        station's)."""
        self.latched = (watch, state)

    def refresh_health(self) -> None:
        if self.latched is not None:
            watch, state = self.latched
            watch.check(state())
        health = {d.name: jsonable(d.health().as_dict()) for d in self.devices}
        self.health = (utc_now(), health)
        self.on_health()

    # --- outbox ---------------------------------------------------------------------------

    def flush_outbox(self) -> None:
        if self.publish is None:
            return
        for stored in self.results.pending():
            if not self.linked():  # the put would be dropped silently: keep it pending
                self.results.failed(stored.result_id, "no Zenoh router connected")
                log.warning("result %s kept pending: no Zenoh router connected", stored.result_id)
                return
            try:
                self.publish(self.keys.results(stored.body_id), stored.payload)
            except Exception as exc:  # the router may be gone: keep it pending
                self.results.failed(stored.result_id, str(exc))
                log.warning("result %s not published: %s", stored.result_id, exc)
                return
            self.results.published(stored.result_id)
            self._recent.append((time.monotonic(), stored.result_id))

    def link_lost(self) -> None:
        """The session lost its router: what was put shortly before goes back in the outbox."""
        now = time.monotonic()
        while self._recent:
            t, result_id = self._recent.popleft()
            if now - t <= LINK_DOUBT_S:
                self.results.requeue(result_id)
                log.warning("result %s put again after the router link is back", result_id)

    async def _outbox_loop(self) -> None:
        was_linked, next_flush = True, 0.0
        while True:
            linked = self.linked()
            if was_linked and not linked:
                self.link_lost()
            now = time.monotonic()
            while self._recent and now - self._recent[0][0] > LINK_DOUBT_S:
                self._recent.popleft()
            if linked and (not was_linked or now >= next_flush):
                self.flush_outbox()
                next_flush = now + OUTBOX_PERIOD_S
            was_linked = linked
            await asyncio.sleep(LINK_CHECK_S)


class LoopWatchdog:
    """Pings the systemd watchdog from a thread, and only while the event loop answers.

    Every `period_s` the thread pings if the loop ran the probe it sent one period before,
    then sends the next probe (`call_soon_threadsafe`). A loop that is stuck (a blocking call,
    a busy callback) runs no probe, so the pings stop and systemd restarts the daemon after
    `WatchdogSec`. FAULT does not stop them: the daemon is alive and says why it is in fault.
    """

    def __init__(self, notifier: Notifier, period_s: float) -> None:
        self.notifier = notifier
        self.period_s = period_s
        self.pings = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, loop: asyncio.AbstractEventLoop) -> None:
        self._thread = threading.Thread(
            target=self._run, args=(loop,), name="watchdog", daemon=True
        )
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(self.period_s + 1.0)

    def _run(self, loop: asyncio.AbstractEventLoop) -> None:
        answered = threading.Event()
        try:
            loop.call_soon_threadsafe(answered.set)
        except RuntimeError:  # the loop is closed
            return
        while not self._stop.wait(self.period_s):
            if answered.is_set():
                self.notifier.watchdog()
                self.pings += 1
            else:
                log.warning(
                    "event loop did not answer within %.1f s: no watchdog ping", self.period_s
                )
            answered.clear()
            try:
                loop.call_soon_threadsafe(answered.set)
            except RuntimeError:
                return
