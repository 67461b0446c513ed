"""The daemon's sequencer: runs, their endings and abort, in process (no devices, no Zenoh)."""

from __future__ import annotations

import asyncio

import pytest

from drivers.errors import Disconnected
from station.api.models import AbortReply, EmptyCommand, MeasureCommand, State
from station.daemon import sequencer as sequencer_module
from station.daemon.sequencer import RunFailed

TIMEOUT_S = 30.0  # generous on a loaded machine


class ScriptedRun:
    """A run whose body is a coroutine function given by the test."""

    def __init__(self, body, label: str = "cycle 7", unsafe: str = "") -> None:
        self.body, self.label, self.aborted = body, label, f"{label} aborted"
        self.unsafe = unsafe
        self.aborts = 0

    async def run(self) -> str:
        return await self.body()

    def abort(self) -> None:
        self.aborts += 1


async def until(predicate) -> None:
    async with asyncio.timeout(TIMEOUT_S):
        while not predicate():  # noqa: ASYNC110 - generic poll of daemon state, bounded by TIMEOUT_S
            await asyncio.sleep(0.01)


def test_a_run_cancelled_before_it_ran_returns_the_station_to_idle(offline_daemon):
    seq = offline_daemon.sequencer

    async def scenario() -> None:
        seq.start(ScriptedRun(lambda: asyncio.sleep(10)), State.WAITING_FOR_BODY, "cycle 7")
        seq.to(State.ABORTING, "abort command")
        seq.task.cancel()  # before the task ran its first line: no handler of its own runs
        await asyncio.wait({seq.task})

    asyncio.run(scenario())
    assert seq.sm.snapshot() == (State.IDLE, "cycle 7 cancelled before it started")
    assert offline_daemon.status().state is State.IDLE


@pytest.mark.parametrize(
    ("error", "state", "reason"),
    [
        (RunFailed("calibration x failed, nothing stored: no ack"), State.IDLE, "no ack"),
        (Disconnected("line_plc", "connection lost"), State.FAULT, "line_plc: connection lost"),
        (ZeroDivisionError("a bug"), State.FAULT, "cycle 8: internal error: a bug"),
    ],
)
def test_how_a_run_ends_decides_idle_or_fault(offline_daemon, error, state, reason):
    seq = offline_daemon.sequencer

    async def broken() -> str:
        raise error

    async def scenario() -> None:
        seq.start(ScriptedRun(broken, "cycle 8"), State.WAITING_FOR_BODY, "cycle 8")
        await asyncio.wait({seq.task})

    asyncio.run(scenario())
    assert seq.state is state
    assert reason in seq.sm.reason
    assert offline_daemon.status().state is state  # status says why
    if state is State.FAULT:
        assert "cycle 8" in offline_daemon.status().reason


@pytest.mark.parametrize("ending", ["failed", "aborted"])
def test_a_run_that_leaves_a_robot_out_of_park_ends_in_fault(offline_daemon, ending):
    seq = offline_daemon.sequencer
    unsafe = "robots left out of park in shared zones (r2 holds left_middle): reset parks them"

    async def body() -> str:
        if ending == "failed":
            raise RunFailed("calibration x failed, nothing stored: capture timeout")
        await asyncio.sleep(10 * TIMEOUT_S)
        return "never"

    async def scenario() -> None:
        seq.start(ScriptedRun(body, "calibration x", unsafe), State.CALIBRATING, "calibration x")
        if ending == "aborted":
            await asyncio.sleep(0)  # the run's first line runs, then the operator aborts
            seq.abort()
        await asyncio.wait({seq.task})

    asyncio.run(scenario())
    assert seq.state is State.FAULT
    assert "r2 holds left_middle" in seq.sm.reason


def test_fault_holds_until_reset_and_reset_names_a_device_still_gone(offline_daemon):
    seq = offline_daemon.sequencer

    async def lost() -> str:
        raise Disconnected("line_plc", "connection lost")

    async def scenario() -> None:
        seq.start(ScriptedRun(lost), State.WAITING_FOR_BODY, "cycle 7")
        await asyncio.wait({seq.task})
        for name in ("measure", "calibrate", "abort", "activate", "ack"):
            assert name in seq.commands
        with pytest.raises(ValueError, match="measure is not accepted in state fault"):
            await offline_daemon.handle("measure", MeasureCommand())
        with pytest.raises(ValueError, match="the fault persists: line_plc not connected"):
            await offline_daemon.handle("reset", EmptyCommand())
        assert seq.state is State.FAULT

    asyncio.run(scenario())


def test_reset_after_an_internal_error_returns_to_idle(offline_daemon):
    seq = offline_daemon.sequencer

    async def scenario() -> None:
        seq.fault("cycle 3: internal error: a bug")
        with pytest.raises(ValueError, match="abort is not accepted in state fault"):
            await offline_daemon.handle("abort", EmptyCommand())
        reply = await offline_daemon.handle("reset", EmptyCommand())
        assert reply.cleared == "cycle 3: internal error: a bug"

    asyncio.run(scenario())
    assert seq.sm.snapshot() == (State.IDLE, "reset (was: cycle 3: internal error: a bug)")


class ParkMotion:
    """Stands in for a robot's motion driver: records its moves; fails while `alarm` is set."""

    def __init__(self) -> None:
        self.moves: list[int] = []
        self.alarm: str | None = "alarm 40 (collision)"

    async def move_to(self, posture: int, timeout_s: float) -> None:
        if self.alarm is not None:
            raise Disconnected("r2_motion", self.alarm)
        self.moves.append(posture)


def test_reset_parks_a_robot_a_calibration_left_in_a_shared_zone(offline_daemon):
    seq, station = offline_daemon.sequencer, offline_daemon.station
    park = station.calibration_postures.calibration_posture
    zone = next(z for z, robots in station.calibration_zones().zones.items() if "r2" in robots)
    motion = ParkMotion()
    station.drivers.robots["r2"].motion = motion  # type: ignore[assignment]
    station.stranded["r2"] = [zone]

    async def scenario() -> None:
        seq.fault("calibration x aborted, nothing stored; robots left out of park")
        with pytest.raises(ValueError, match="the fault persists: parking r2_motion"):
            await offline_daemon.handle("reset", EmptyCommand())
        assert seq.state is State.FAULT
        motion.alarm = None
        await offline_daemon.handle("reset", EmptyCommand())

    asyncio.run(scenario())
    assert seq.state is State.IDLE
    assert motion.moves == [park]
    assert station.stranded == {}


def test_an_abort_the_run_does_not_honour_ends_in_fault(offline_daemon, monkeypatch):
    monkeypatch.setattr(sequencer_module, "ABORT_DEADLINE_S", 0.3)
    monkeypatch.setattr(sequencer_module, "ABORT_RECANCEL_S", 0.05)
    seq = offline_daemon.sequencer
    cancels = 0
    release = asyncio.Event()

    async def stubborn() -> str:
        """A step that swallows every cancellation until released (the bug abort guards)."""
        nonlocal cancels
        while not release.is_set():
            try:
                await release.wait()
            except asyncio.CancelledError:
                cancels += 1
        return "ended late"

    run = ScriptedRun(stubborn, "cycle 9")

    async def scenario() -> None:
        seq.start(run, State.WAITING_FOR_BODY, "cycle 9")
        await asyncio.sleep(0)
        try:
            reply = await offline_daemon.handle("abort", EmptyCommand())
            assert reply == AbortReply(aborted=State.WAITING_FOR_BODY)
            await until(lambda: seq.state is State.FAULT)
        finally:
            release.set()
        await asyncio.wait({seq.task})

    asyncio.run(scenario())
    assert cancels >= 2
    assert run.aborts >= 2
    # the run that ended late does not take the station out of FAULT
    assert seq.sm.snapshot() == (State.FAULT, "abort: cycle 9 did not end within 0.3 s")
