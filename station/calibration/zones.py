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
in parallel. A step that fails leaves the robot where it stopped and keeps its zones (the run
ends; the interlock is the run's own, `Station.instruments`).
"""

from __future__ import annotations

import time
from collections.abc import AsyncIterator, Mapping, Sequence
from contextlib import asynccontextmanager
from dataclasses import dataclass, field

from drivers.robot_motion.interface import RobotMotion
from station.sequencer.interlock import ZoneInterlock


@dataclass
class CalibrationZones:
    """`zones`: zone name -> robots sharing it; `park_posture`: where a robot gives its zones
    back (the calibration posture); moves to it get `move_timeout_s`."""

    zones: Mapping[str, Sequence[str]]
    park_posture: int
    move_timeout_s: float
    interlock: ZoneInterlock = field(init=False)
    # (monotonic s, robot, "take" or "give", zone)
    log: list[tuple[float, str, str, str]] = field(default_factory=list)
    waited_s: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.interlock = ZoneInterlock(self.zones)

    def shared(self, robot: str) -> list[str]:
        """The zones `robot` shares, in name order."""
        return sorted(z for z, robots in self.zones.items() if robot in robots)

    @asynccontextmanager
    async def away(self, robot: str, motion: RobotMotion) -> AsyncIterator[None]:
        """Hold `robot`'s zones while the body moves it; on a normal exit park it, then give
        them back (see the module docstring)."""
        zones = [z for z in self.shared(robot) if self.interlock.holders.get(z) != robot]
        waited = await self.interlock.take(robot, zones)
        self.waited_s[robot] = self.waited_s.get(robot, 0.0) + waited
        now = time.monotonic()
        self.log += [(now, robot, "take", z) for z in zones]
        yield
        if not zones:  # an outer `away` of the same robot holds them and parks it
            return
        await motion.move_to(self.park_posture, self.move_timeout_s)
        now = time.monotonic()
        self.log += [(now, robot, "give", z) for z in zones]
        self.interlock.give(robot, zones)
