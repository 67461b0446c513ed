"""Calibration zones (station/calibration/zones.py): neighbours' calibration moves take turns,
a robot parks before it gives its zones back, robots that share no zone move in parallel, a
failed step parks too, and a robot left out of park (its park failed, or an abort) keeps its
zones into the next run."""

from __future__ import annotations

import asyncio

import pytest

from station.calibration.zones import CalibrationZones

ZONES = {"left_middle": ("r1", "r2"), "right_middle": ("r3", "r4")}
PARK = 1000


class Motion:
    """Records (robot, posture, start, end) of each move on the shared `moves` list."""

    def __init__(self, name: str, moves: list[tuple[str, int, float, float]]) -> None:
        self.name = name
        self.moves = moves

    async def move_to(self, posture: int, timeout_s: float) -> None:
        t0 = asyncio.get_running_loop().time()
        await asyncio.sleep(0.01)
        self.moves.append((self.name, posture, t0, asyncio.get_running_loop().time()))


async def _calibrate(zones: CalibrationZones, motion: Motion, postures: list[int]) -> None:
    async with zones.away(motion.name, motion):  # type: ignore[arg-type]
        for p in postures:
            await motion.move_to(p, 1.0)


def _span(moves, robot):
    mine = [m for m in moves if m[0] == robot]
    return mine[0][2], mine[-1][3]


def test_neighbours_take_turns_and_park_before_giving_back():
    async def run():
        zones = CalibrationZones(ZONES, PARK, 5.0)
        moves: list[tuple[str, int, float, float]] = []
        robots = {r: Motion(r, moves) for r in ("r1", "r2", "r3")}
        await asyncio.gather(*(_calibrate(zones, m, [3001, 3002, 3003]) for m in robots.values()))
        return zones, moves

    zones, moves = asyncio.run(run())
    (a0, a1), (b0, b1) = _span(moves, "r1"), _span(moves, "r2")
    assert a1 <= b0 or b1 <= a0  # r1 and r2 never move at once
    r3 = _span(moves, "r3")
    assert r3[0] < max(a1, b1)  # r3 shares no zone with them: in parallel
    for r in ("r1", "r2"):
        assert [m[1] for m in moves if m[0] == r][-1] == PARK
    assert [m[1] for m in moves if m[0] == "r3"][-1] == PARK
    assert zones.interlock.holders == {}
    gives = [e for e in zones.log if e[2] == "give"]
    assert sorted(e[1] for e in gives) == ["r1", "r2", "r3"]


def test_without_a_shared_zone_neighbours_overlap():
    """The same calibrations when r1 and r2 share no zone: they move at once (the check of the
    test above can fail)."""

    async def run():
        zones = CalibrationZones({"right_middle": ("r3", "r4")}, PARK, 5.0)
        moves: list[tuple[str, int, float, float]] = []
        await asyncio.gather(*(_calibrate(zones, Motion(r, moves), [3001]) for r in ("r1", "r2")))
        return moves

    moves = asyncio.run(run())
    (a0, a1), (b0, b1) = _span(moves, "r1"), _span(moves, "r2")
    assert a1 > b0
    assert b1 > a0


class FailingPark(Motion):
    """A motion whose move to the park posture fails (the controller in alarm)."""

    async def move_to(self, posture: int, timeout_s: float) -> None:
        if posture == PARK:
            raise RuntimeError("alarm 40")
        await super().move_to(posture, timeout_s)


async def _failing_step(zones: CalibrationZones, motion: Motion) -> None:
    async def step() -> None:
        async with zones.away(motion.name, motion):  # type: ignore[arg-type]
            await motion.move_to(3001, 1.0)
            raise RuntimeError("camera gone")

    with pytest.raises(RuntimeError, match="camera gone"):
        await step()


def test_a_failed_step_parks_the_robot_and_gives_its_zones_back():
    async def run():
        zones = CalibrationZones(ZONES, PARK, 5.0)
        moves: list[tuple[str, int, float, float]] = []
        await _failing_step(zones, Motion("r1", moves))
        return zones, moves

    zones, moves = asyncio.run(run())
    assert [m[1] for m in moves] == [3001, PARK]
    assert zones.interlock.holders == {}
    assert zones.stranded == {}


def test_a_retry_after_a_failed_step_parks_and_lets_the_neighbour_in():
    """A redo capture that fails, then its retry: the robot is parked after each, and its
    neighbour's run is not blocked (it once waited for ever on a zone nobody gave back)."""

    async def run():
        zones = CalibrationZones(ZONES, PARK, 5.0)
        moves: list[tuple[str, int, float, float]] = []
        r1, r2 = Motion("r1", moves), Motion("r2", moves)
        await _failing_step(zones, r1)
        await _calibrate(zones, r1, [3001])
        async with asyncio.timeout(5.0):
            await _calibrate(zones, r2, [3002])
        return zones, moves

    zones, moves = asyncio.run(run())
    assert [m[1] for m in moves if m[0] == "r1"] == [3001, PARK, 3001, PARK]
    assert [m[1] for m in moves if m[0] == "r2"] == [3002, PARK]
    assert zones.interlock.holders == {}


def test_a_failed_park_or_an_abort_strands_the_robot_and_the_next_run_starts_with_it():
    async def run():
        stranded: dict[str, list[str]] = {}
        first = CalibrationZones(ZONES, PARK, 5.0, stranded=stranded)
        moves: list[tuple[str, int, float, float]] = []
        await _failing_step(first, FailingPark("r1", moves))
        after_failure = dict(stranded)

        inside = asyncio.Event()

        async def aborted() -> None:
            async with first.away("r3", Motion("r3", moves)):  # type: ignore[arg-type]
                inside.set()
                await asyncio.Event().wait()  # until the abort

        task = asyncio.create_task(aborted())
        await inside.wait()
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        after_abort = dict(stranded)

        second = CalibrationZones(ZONES, PARK, 5.0, stranded=stranded)
        r2 = asyncio.create_task(_calibrate(second, Motion("r2", moves), [3002]))
        for _ in range(5):  # loop turns (no clock): r2 runs until it waits for left_middle
            await asyncio.sleep(0)
        r2_waited = not [e for e in second.log if e[1] == "r2"]  # no take yet: r1 stands there
        async with second.away("r1", Motion("r1", moves)):  # type: ignore[arg-type]
            pass  # the stranded robot's next run parks it first thing it ends
        await asyncio.wait_for(r2, 5.0)
        return after_failure, after_abort, r2_waited, second, stranded, moves

    after_failure, after_abort, r2_waited, second, stranded, moves = asyncio.run(run())
    assert after_failure == {"r1": ["left_middle"]}
    assert after_abort == {"r1": ["left_middle"], "r3": ["right_middle"]}
    assert r2_waited
    assert [m[1] for m in moves if m[0] == "r3"] == []  # aborted: not moved
    assert stranded == {"r3": ["right_middle"]}
    assert second.interlock.holders == {"right_middle": "r3"}


def test_a_nested_away_parks_once():
    async def run():
        zones = CalibrationZones(ZONES, PARK, 5.0)
        moves: list[tuple[str, int, float, float]] = []
        motion = Motion("r1", moves)
        async with zones.away("r1", motion):  # type: ignore[arg-type]
            async with zones.away("r1", motion):  # type: ignore[arg-type]
                await motion.move_to(3001, 1.0)
            assert zones.interlock.holders == {"left_middle": "r1"}
        return zones, moves

    zones, moves = asyncio.run(run())
    assert [m[1] for m in moves] == [3001, PARK]
    assert zones.interlock.holders == {}
