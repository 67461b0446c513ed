"""The interference zones during calibrations: neighbours never move in a shared zone at once.

The calibration postures (sweeps, campaign, sensor views) are taught for one robot at a time,
and many of them lie in a zone that robot shares with its neighbour (on the simulated cell:
the first three postures of a joint-1 sweep, about a quarter of each 2c campaign, all 15 sensor
views of r2 and r4). The station knows the zones by name and robots only (the zone plan,
`[cycle] zone_plan_file`), not their boxes, so it cannot tell which calibration posture or move
enters one. Rule: a robot takes every zone it shares (the same `ZoneInterlock` as the cycle's,
zones in name order, first come first served) before its first calibration move, and gives
them back only once it stands at its park posture, the calibration posture (outside every zone:
the robots start there and the cycle's plan checks its postures against the same zones). So the
motion of neighbouring robots is serialised during calibrations; robots that share no zone move
in parallel. Nesting (a redo capture inside a robot's run) is counted: only the outermost
`away` of a robot takes, parks and gives back. A step that fails (an exception) still parks
the robot and gives its zones back; if that park move fails too, or the run is cancelled (an
abort: the robot stays where it stopped), the robot keeps its zones and is listed in
`stranded` (robot -> zones), a map the station keeps across runs: the next run's interlock
starts with those zones held by that robot, the daemon goes to FAULT naming it, and its reset
parks it (station/daemon/service.py).
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import AsyncIterator, Callable, Mapping, Sequence
from contextlib import asynccontextmanager
from dataclasses import dataclass, field

from drivers.robot_motion.interface import RobotMotion
from station.sequencer.interlock import ZoneInterlock


@dataclass
class CalibrationZones:
    """`zones`: zone name -> robots sharing it; `park_posture`: where a robot gives its zones
    back (the calibration posture); moves to it get `move_timeout_s`; `stranded`: robots that
    hold zones out of park (shared with the station, see the module docstring)."""

    zones: Mapping[str, Sequence[str]]
    park_posture: int
    move_timeout_s: float
    stranded: dict[str, list[str]] = field(default_factory=dict)
    # called with robot -> held zones after every take and give (station.store.zone_journal)
    journal: Callable[[dict[str, list[str]]], None] | None = None
    interlock: ZoneInterlock = field(init=False)
    # (monotonic s, robot, "take" or "give", zone)
    log: list[tuple[float, str, str, str]] = field(default_factory=list)
    waited_s: dict[str, float] = field(default_factory=dict)
    _depth: dict[str, int] = field(default_factory=dict)
    _seeded: bool = False

    def __post_init__(self) -> None:
        self.interlock = ZoneInterlock(self.zones)

    def shared(self, robot: str) -> list[str]:
        """The zones `robot` shares, in name order."""
        return sorted(z for z, robots in self.zones.items() if robot in robots)

    def held(self, robot: str) -> list[str]:
        """The zones `robot` holds now."""
        return sorted(z for z, r in self.interlock.holders.items() if r == robot)

    @asynccontextmanager
    async def away(self, robot: str, motion: RobotMotion) -> AsyncIterator[None]:
        """Hold `robot`'s zones while the body moves it; when the outermost `away` of the robot
        ends, park it and give them back (see the module docstring)."""
        if not self._seeded:  # robots a previous run left out of park hold their zones
            self._seeded = True
            for other, zones in sorted(self.stranded.items()):
                await self.interlock.take(other, zones)
        depth = self._depth.get(robot, 0)
        if depth == 0:
            zones = [z for z in self.shared(robot) if self.interlock.holders.get(z) != robot]
            waited = await self.interlock.take(robot, zones)
            self.waited_s[robot] = self.waited_s.get(robot, 0.0) + waited
            now = time.monotonic()
            self.log += [(now, robot, "take", z) for z in zones]
            self._write_journal()
        self._depth[robot] = depth + 1
        try:
            yield
        except asyncio.CancelledError:
            self._leave(robot)
            raise
        except BaseException:
            if self._leave(robot) == 0:
                with contextlib.suppress(Exception):  # the step's own error is the one raised
                    await self.park(robot, motion)
            raise
        if self._leave(robot) == 0:
            await self.park(robot, motion)

    def _leave(self, robot: str) -> int:
        """One `away` of `robot` ends: the depth left; at 0 its held zones are stranded until
        it is parked."""
        depth = self._depth[robot] - 1
        self._depth[robot] = depth
        if depth == 0 and self.held(robot):
            self.stranded[robot] = self.held(robot)
        return depth

    async def park(self, robot: str, motion: RobotMotion) -> None:
        """Move `robot` to the park posture, then give back every zone it holds."""
        await motion.move_to(self.park_posture, self.move_timeout_s)
        zones = self.held(robot)
        now = time.monotonic()
        self.log += [(now, robot, "give", z) for z in zones]
        self.interlock.give(robot, zones)
        self.stranded.pop(robot, None)
        self._write_journal()

    def _write_journal(self) -> None:
        if self.journal is not None:
            held: dict[str, list[str]] = {}
            for zone, robot in self.interlock.holders.items():
                held.setdefault(robot, []).append(zone)
            self.journal(held)


def stranded_text(stranded: Mapping[str, Sequence[str]]) -> str:
    """The FAULT reason for robots left out of park ("" when none)."""
    if not stranded:
        return ""
    left = ", ".join(f"{r} holds {'+'.join(z)}" for r, z in sorted(stranded.items()))
    return f"robots left out of park in shared zones ({left}): reset parks them"
