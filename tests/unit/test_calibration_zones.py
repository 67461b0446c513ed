"""Calibration zones (station/calibration/zones.py): neighbours' calibration moves take turns,
a robot parks before it gives its zones back, robots that share no zone move in parallel, and a
failed step keeps the zones."""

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


def test_a_failed_step_keeps_the_zones_and_does_not_park():
    async def run():
        zones = CalibrationZones(ZONES, PARK, 5.0)
        moves: list[tuple[str, int, float, float]] = []
        motion = Motion("r1", moves)

        async def failing() -> None:
            async with zones.away("r1", motion):  # type: ignore[arg-type]
                await motion.move_to(3001, 1.0)
                raise RuntimeError("camera gone")

        with pytest.raises(RuntimeError, match="camera gone"):
            await failing()
        return zones, moves

    zones, moves = asyncio.run(run())
    assert zones.interlock.holders == {"left_middle": "r1"}
    assert [m[1] for m in moves] == [3001]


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
