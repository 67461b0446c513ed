"""Robot joint readout over CAN: latest consistent joint vector with age, read in batches.

Frames come from a `FrameSource` (`drivers.can_joints.sources`): the driver's own bulk client for
socketcand (host/port in bus_options), else a python-can bus (`can.Bus(interface=...,
channel=..., **bus_options)`: socketcan, pcan, kvaser, virtual). TPDO1 frames are grouped per
cycle counter by `CycleAssembler`. Lifecycle and reconnect come from `drivers.base.DeviceDriver`;
a watchdog reopens the link when no complete vector arrived for `silence_timeout_s`.

Threads and batching (a station receives 4 robots x 6 axes x 250 Hz = 6000 frames/s): a receive
thread per reader drains its source, then sleeps `poll_period_s` while nobody waits in
`next_joints`, so each wake-up handles tens of frames; the frames are assembled with a few
Python operations each and only the newest completed cycle of a batch is decoded into a
`JointVector` and published by replacing `_latest` (one reference). While a `next_joints` call
waits, the thread does not sleep: it handles frames as they arrive and hands the vector to the
loop. A lost link (receive error, EOF) is handed to the loop once per bus generation and ends
the thread (the loop owns the link and reopens it). A frame whose handling raises is dropped,
counted and logged with its traceback.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import can

from drivers.base import DeviceDriver, LinkConfig
from drivers.can_joints.assembler import CycleAssembler, JointVector, RawCycle
from drivers.can_joints.codec import (
    ERROR_FLAG,
    EXTENDED_FLAG,
    NODE_ID_MAX,
    NODE_ID_MIN,
    TPDO1_BASE,
    CanFrameError,
    FrameKind,
    RawFrame,
    classify,
    decode_emcy,
    decode_heartbeat,
    decode_tpdo,
)
from drivers.can_joints.sources import (
    FrameSource,
    PythonCanSource,
    SocketcandHandshakeError,
    open_socketcand,
)
from drivers.errors import (
    DeviceReportedError,
    DeviceTimeout,
    Disconnected,
    ProtocolError,
    StaleData,
)

log = logging.getLogger(__name__)

# Longest a receive thread blocks in one `wait` (bounds how long closing takes on a python-can
# bus, whose wait cannot be interrupted).
RECEIVE_BLOCK_S = 0.1

INTERFACES = ("socketcand", "socketcan", "pcan", "kvaser", "virtual")


@dataclass(frozen=True)
class CanJointConfig:
    """One robot's joint readout.

    interface/channel/bus_options: socketcand needs bus_options host and port (read by the
    driver's own client); the other interfaces go to `can.Bus` (pcan/kvaser take bitrate
    there). node_ids: CANopen node of axis 1..6. counts_per_deg: encoder counts per degree of
    each axis (sign included). max_age_s: default age limit of `read_joints`.
    silence_timeout_s: reopen the bus after this long without a complete joint vector.
    poll_period_s: while nobody waits in `next_joints`, frames are handled in batches this far
    apart (the latest vector is then up to this much older than the bus; less than max_age_s).
    """

    interface: str
    channel: str
    counts_per_deg: tuple[float, ...]
    name: str = "robot_joints"
    bus_options: dict[str, Any] = field(default_factory=dict)
    node_ids: tuple[int, ...] = (1, 2, 3, 4, 5, 6)
    max_age_s: float = 0.1
    silence_timeout_s: float = 0.5
    poll_period_s: float = 0.05
    link: LinkConfig = field(default_factory=LinkConfig)

    def __post_init__(self) -> None:
        if self.interface not in INTERFACES:
            raise ValueError(f"interface: {self.interface!r} is not one of {INTERFACES}")
        if not self.channel:
            raise ValueError("channel: empty")
        if len(self.counts_per_deg) != len(self.node_ids):
            raise ValueError(
                f"counts_per_deg: {len(self.counts_per_deg)} entries for "
                f"{len(self.node_ids)} node_ids"
            )
        if any(not NODE_ID_MIN <= n <= NODE_ID_MAX for n in self.node_ids):
            raise ValueError(f"node_ids: CANopen node ids are 1..127, got {self.node_ids}")
        if self.interface == "socketcand":
            missing = [k for k in ("host", "port") if k not in self.bus_options]
            if missing:
                raise ValueError(f"bus_options: interface socketcand needs {missing}")
        for name in ("max_age_s", "silence_timeout_s", "poll_period_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)!r}")
        if self.poll_period_s >= min(self.max_age_s, self.silence_timeout_s):
            raise ValueError(
                f"poll_period_s: {self.poll_period_s} must be below max_age_s and silence_timeout_s"
            )


class _Receiver(threading.Thread):
    """Drains one bus generation's source and hands the batches to the reader."""

    def __init__(
        self,
        reader: CanJointReader,
        source: FrameSource,
        generation: int,
        loop: asyncio.AbstractEventLoop,
    ) -> None:
        super().__init__(name=f"{reader.name}-receive", daemon=True)
        self._reader = reader
        self.source = source
        self._generation = generation
        self._loop = loop
        self.stopping = False
        self.wake = threading.Event()  # set by a new `next_joints` call: stop sleeping

    def run(self) -> None:
        reader, source, period_s = self._reader, self.source, self._reader.config.poll_period_s
        quiet_mono_s = time.monotonic()  # the source was last drained (empty) at this time
        backlog = True
        try:
            while not self.stopping:
                t_read = time.monotonic()
                if backlog:  # what came in while the thread slept: after the previous drain
                    frames, problems = source.drain()
                    arrived_after_mono_s = quiet_mono_s
                elif source.wait(RECEIVE_BLOCK_S):  # read as it arrives: counts as arrived now
                    t_read = time.monotonic()
                    frames, problems = source.drain()
                    arrived_after_mono_s = t_read
                else:
                    frames, problems = [], []
                    arrived_after_mono_s = t_read
                if self.stopping:
                    break
                quiet_mono_s, backlog = t_read, False
                if frames or problems:
                    reader._on_frames(frames, problems, arrived_after_mono_s)
                if not reader._waiters:
                    self.wake.wait(period_s)
                    self.wake.clear()
                    backlog = True
        except (OSError, can.CanError) as exc:
            if not self.stopping:
                with contextlib.suppress(RuntimeError):  # the loop is closed: nobody to tell
                    self._loop.call_soon_threadsafe(self._lost, f"bus receive failed: {exc}")

    def _lost(self, reason: str) -> None:
        if self._generation == self._reader._generation:
            self._reader._link_lost(reason)


class CanJointReader(DeviceDriver):
    """Keeps the latest consistent joint vector of one robot (implements `JointReadout`)."""

    def __init__(self, config: CanJointConfig) -> None:
        super().__init__(config.name, config.link)
        self.config = config
        self._assembler = CycleAssembler(config.node_ids, config.counts_per_deg)
        self._tpdo_nodes = {TPDO1_BASE + node: node for node in config.node_ids}
        self._receiver: _Receiver | None = None
        self._generation = 0
        self._latest: JointVector | None = None
        self._last_cycle: int | None = None  # cycle counter of the last completed cycle
        self._last_progress_mono_s = 0.0
        self._loop: asyncio.AbstractEventLoop | None = None
        # (monotonic time of the call, future) of every waiting `next_joints`
        self._waiters: list[tuple[float, asyncio.Future[JointVector]]] = []
        self._watchdog: asyncio.Task[None] | None = None
        self._nmt: dict[int, tuple[int, float]] = {}
        self._emcy: dict[int, int] = {}
        self._prev_faulted: tuple[int, ...] = ()  # faulted axes of the last completed cycle
        self._health.extra.update(
            vectors=0,
            bus_error_frames=0,
            foreign_frames=0,
            foreign_node_frames=0,
            incomplete_cycles=0,
            duplicate_frames=0,
        )

    # ---------------------------------------------------------------- lifecycle
    async def connect(self) -> None:
        await super().connect()
        if self._watchdog is None:
            self._watchdog = asyncio.get_running_loop().create_task(self._watch_silence())

    async def close(self) -> None:
        if self._watchdog is not None:
            self._watchdog.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._watchdog
            self._watchdog = None
        await super().close()
        for _t, fut in self._waiters:
            if not fut.done():
                fut.set_exception(Disconnected(self.name, "reader closed"))
        self._waiters.clear()

    async def __aenter__(self) -> CanJointReader:
        await self.connect()
        return self

    async def __aexit__(self, *_exc: object) -> None:
        await self.close()

    # ---------------------------------------------------------------- reading
    def read_joints(self, max_age_s: float | None = None) -> JointVector:
        """Latest consistent vector. Raises StaleData when older than `max_age_s` (config
        default), Disconnected when none arrived and the bus is down, DeviceReportedError when
        an axis reports a drive fault (code: its EMCY error code, else its statusword)."""
        limit_s = self.config.max_age_s if max_age_s is None else max_age_s
        vector = self._latest
        if vector is None:
            if not self.connected:
                raise Disconnected(
                    self.name, f"no joint vector received ({self._health.last_error})"
                )
            message = "no complete joint vector received yet"
            self._health.error("stale_data", message)
            raise StaleData(self.name, message)
        age_s = time.monotonic() - vector.t_received_mono_s
        if age_s > limit_s:
            message = (
                f"joint vector of cycle {vector.cycle} is {age_s * 1e3:.1f} ms old, "
                f"limit {limit_s * 1e3:.1f} ms"
            )
            self._health.error("stale_data", message)
            raise StaleData(self.name, message)
        self._raise_on_fault(vector)
        return vector

    async def next_joints(self, timeout_s: float) -> JointVector:
        """Wait for the next vector completed from frames that arrived after this call;
        DeviceTimeout after `timeout_s`."""
        fut: asyncio.Future[JointVector] = asyncio.get_running_loop().create_future()
        waiter = (time.monotonic(), fut)
        self._waiters.append(waiter)
        if self._receiver is not None:
            self._receiver.wake.set()
        try:
            async with asyncio.timeout(timeout_s):  # wait_for (3.11) can lose a cancellation
                vector = await fut
        except TimeoutError:
            message = f"no joint vector within {timeout_s} s"
            self._health.error("timeouts", message)
            raise DeviceTimeout(self.name, message) from None
        finally:
            if waiter in self._waiters:
                self._waiters.remove(waiter)
        self._raise_on_fault(vector)
        return vector

    def nmt_states(self) -> dict[int, tuple[int, float]]:
        """node id -> (NMT state of its last heartbeat, monotonic time it was handled)."""
        return dict(self._nmt)

    def active_emergencies(self) -> dict[int, int]:
        """node id -> EMCY error code not yet reset (code 0x0000 resets)."""
        return dict(self._emcy)

    # ---------------------------------------------------------------- DeviceDriver
    async def _open(self) -> None:
        source = await self._open_source()
        try:  # a first read: a bus that fails at once fails the open
            frames, problems = await asyncio.to_thread(source.drain)
        except (OSError, can.CanError) as exc:
            source.close()
            raise Disconnected(self.name, f"lost while opening: bus receive failed: {exc}") from exc
        self._generation += 1
        self._assembler.reset()
        self._last_cycle = None
        self._loop = asyncio.get_running_loop()
        self._receiver = _Receiver(self, source, self._generation, self._loop)
        self._last_progress_mono_s = time.monotonic()
        self._on_frames(frames, problems, self._last_progress_mono_s)
        self._receiver.start()
        log.info("%s: opened %s channel %s", self.name, self.config.interface, self.config.channel)

    async def _close(self) -> None:
        receiver, self._receiver = self._receiver, None
        self._generation += 1
        if receiver is not None:
            receiver.stopping = True
            receiver.wake.set()
            receiver.source.interrupt()
            await asyncio.to_thread(receiver.join, 2 * RECEIVE_BLOCK_S + 1.0)
            receiver.source.close()

    # ---------------------------------------------------------------- internals (event loop)
    async def _open_source(self) -> FrameSource:
        cfg = self.config
        if cfg.interface == "socketcand":
            host, port = str(cfg.bus_options["host"]), int(cfg.bus_options["port"])
            try:
                return await open_socketcand(host, port, cfg.channel)
            except SocketcandHandshakeError as exc:
                if exc.greeting:
                    self._health.error("framing_errors", str(exc))
                    raise ProtocolError(self.name, str(exc)) from exc
                raise Disconnected(
                    self.name, f"cannot open socketcand {cfg.channel}: {exc}"
                ) from exc
        return PythonCanSource(await self._create_bus())

    async def _create_bus(self) -> can.BusABC:
        """can.Bus() may block (driver and device set-up): run it in a thread."""
        cfg = self.config
        task = asyncio.ensure_future(
            asyncio.to_thread(
                can.Bus, interface=cfg.interface, channel=cfg.channel, **cfg.bus_options
            )
        )
        try:
            return await asyncio.shield(task)
        except asyncio.CancelledError:
            task.add_done_callback(_shutdown_late_bus)  # connect timeout: do not leak the bus
            raise
        except can.CanError as exc:
            raise Disconnected(
                self.name, f"cannot open {cfg.interface} {cfg.channel}: {exc}"
            ) from exc

    async def _watch_silence(self) -> None:
        limit_s = self.config.silence_timeout_s
        while True:
            await asyncio.sleep(limit_s / 4)
            silence_s = time.monotonic() - self._last_progress_mono_s
            if self.connected and silence_s > limit_s:
                message = f"no joint vector for {silence_s:.2f} s"
                self._health.error("timeouts", message)
                self._link_lost(message)

    def _raise_on_fault(self, vector: JointVector) -> None:
        if not vector.faulted_axes:
            return
        axis = vector.faulted_axes[0]
        node = self.config.node_ids[axis - 1]
        emcy = self._emcy.get(node)
        code = f"0x{emcy:04X}" if emcy is not None else f"SW0x{vector.statuswords[axis - 1]:04X}"
        raise DeviceReportedError(
            self.name,
            code,
            f"drive fault on axes {list(vector.faulted_axes)} (first: axis {axis}, node {node})",
        )

    def _deliver(self, vector: JointVector, arrived_after_mono_s: float) -> None:
        """Resolve the waiters that called before the frames completing `vector` arrived (known
        to have arrived after `arrived_after_mono_s`); the others wait on."""
        later = []
        for t_called, fut in self._waiters:
            if t_called > arrived_after_mono_s:
                later.append((t_called, fut))
            elif not fut.done():
                fut.set_result(vector)
        self._waiters = later

    # ---------------------------------------------------------------- receive thread
    def _count_extra(self, key: str, n: int = 1) -> None:
        extra = self._health.extra
        extra[key] = int(extra[key]) + n

    def _on_frames(
        self, frames: list[RawFrame], problems: list[str], arrived_after_mono_s: float
    ) -> None:
        """Handle one batch (frames that arrived after `arrived_after_mono_s`)."""
        for problem in problems:
            self._health.error("framing_errors", problem)
        add, tpdo_nodes = self._assembler.add, self._tpdo_nodes
        newest: RawCycle | None = None
        completed = 0
        for can_id, data, t_sample_s in frames:
            try:
                node = tpdo_nodes.get(can_id)
                if node is None:
                    self._on_other(can_id, data)
                    continue
                cycle = add(node, data, t_sample_s)
                if cycle is None:
                    continue
                if cycle.cycle == self._last_cycle:  # the counter moves every sync: a repeat
                    self._health.error(
                        "stale_data", f"TPDO cycle {cycle.cycle} repeated: stale drive data"
                    )
                    continue
                self._last_cycle = cycle.cycle
                completed += 1
                newest = cycle
                faulted = cycle.faulted_axes
                if faulted != self._prev_faulted:
                    if faulted:
                        self._health.error("device_errors", f"drive fault on axes {list(faulted)}")
                    self._prev_faulted = faulted
            except CanFrameError as exc:
                self._health.error("framing_errors", str(exc))
            except Exception as exc:  # a bug in handling one frame must not look like a dead bus
                self._health.error("protocol_errors", f"frame 0x{can_id:X}: {exc}")
                log.exception("%s: frame 0x%X dropped", self.name, can_id)
        extra = self._health.extra
        extra["incomplete_cycles"] = self._assembler.incomplete_cycles
        extra["duplicate_frames"] = self._assembler.duplicate_frames
        if newest is None:
            return
        vector = self._assembler.vector(newest, time.time(), time.monotonic())
        self._latest = vector
        self._count_extra("vectors", completed)
        self._last_progress_mono_s = vector.t_received_mono_s
        self._health.ok()
        if self._waiters and self._loop is not None:
            self._loop.call_soon_threadsafe(self._deliver, vector, arrived_after_mono_s)

    def _on_other(self, can_id: int, data: bytes) -> None:
        """Any frame but a configured node's TPDO1: heartbeat, EMCY, error, foreign."""
        if can_id & ERROR_FLAG:
            self._count_extra("bus_error_frames")
            return
        kind_node = None if can_id & EXTENDED_FLAG else classify(can_id)
        if kind_node is None:
            self._count_extra("foreign_frames")
            return
        kind, node = kind_node
        if kind is FrameKind.TPDO1:
            decode_tpdo(can_id, data)  # a wrong DLC is a framing error even from another node
            self._count_extra("foreign_node_frames")
        elif kind is FrameKind.HEARTBEAT:
            hb = decode_heartbeat(can_id, data)
            self._nmt[node] = (hb.nmt_state, time.monotonic())
        else:
            em = decode_emcy(can_id, data)
            if em.error_code == 0:
                self._emcy.pop(node, None)
            else:
                self._emcy[node] = em.error_code
                self._health.error("device_errors", f"EMCY node {node} 0x{em.error_code:04X}")


def _shutdown_late_bus(task: asyncio.Future[can.BusABC]) -> None:
    if not task.cancelled() and task.exception() is None:
        task.result().shutdown()
