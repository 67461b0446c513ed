"""The zone interlock as the cycle uses it: per robot, the postures in their order and the lock
steps along them, the zones taken before each move and given back after it, every zone given
back when a robot's run ends (done, fault or abort), and a log of every take and give with its
time (monotonic s), from which a check can show that no two robots were ever in one zone.

Zones by posture (`zones_by_posture`): which zones each posture of a robot lies in. A move
crosses the zones of the posture it leaves and of the one it goes to (the stop before the first
posture is the robot's start, in no zone); a robot's last posture must lie outside every zone,
since the cycle leaves it parked there. A posture's approach posture (station/approach.py) is
part of its stop: `before_move`/`after_move` bracket the whole `move_to`, via included, and the
plan's zones of a stop are those of the via and the posture (bench/bench_cycle_time.py).

Zone plan file (TOML, written by `python -m bench.bench_cycle_time --write-plan` from the optimised
tours of `station.sequencer.order`): `schema_version = 1`; `[[zones]]` name, robots;
`[[robots]]` name and `[[robots.steps]]` posture, take, give (zone names), in the order the
robot visits its postures, the lock steps of the path-sampled plan (the way home excluded: the
cycle gives every zone back when a robot ends).
"""

from __future__ import annotations

import time
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, TypeVar

from station.sequencer.interlock import LockStep, ZoneInterlock, ZonePlan, lock_steps


class _AtPosture(Protocol):
    posture: int


F = TypeVar("F", bound=_AtPosture)


def posture_plan(postures: Sequence[int], zones_of: Mapping[int, Iterable[str]]) -> ZonePlan:
    """The ZonePlan of a robot visiting `postures` in order (posture -> its zones)."""
    stops = [frozenset(zones_of.get(p, ())) for p in postures]
    moves = [stops[i] | (stops[i - 1] if i else frozenset()) for i in range(len(stops))]
    if stops and stops[-1]:
        raise ValueError(
            f"posture {postures[-1]} is the last and lies in zones {sorted(stops[-1])}: "
            "a robot's program must end outside every zone"
        )
    return ZonePlan(tuple(moves), tuple(stops))


@dataclass
class ZoneGuard:
    """Lock steps per robot and posture around one `ZoneInterlock` (see the module docstring)."""

    interlock: ZoneInterlock
    steps: dict[str, dict[int, LockStep]]  # robot -> posture -> locks of the move into it
    # (monotonic s, robot, "take" or "give", zone)
    log: list[tuple[float, str, str, str]] = field(default_factory=list)

    @classmethod
    def build(
        cls,
        interlock: ZoneInterlock,
        orders: Mapping[str, Sequence[int]],
        zones_by_posture: Mapping[str, Mapping[int, Iterable[str]]],
    ) -> ZoneGuard:
        """`orders`: each robot's postures in the order the cycle visits them."""
        steps = {}
        for robot, postures in orders.items():
            locks = lock_steps(posture_plan(postures, zones_by_posture.get(robot, {})))
            steps[robot] = dict(zip(postures, locks, strict=True))
        return cls(interlock, steps)

    def order(self, robot: str, features: Sequence[F]) -> list[F]:
        """`features` (one per posture) in the robot's order (as given without one)."""
        rank = {p: i for i, p in enumerate(self.steps.get(robot, {}))}
        missing = [f.posture for f in features if f.posture not in rank]
        if rank and missing:
            raise ValueError(f"robot {robot}: postures {missing} are not in its zone order")
        return sorted(features, key=lambda f: rank.get(f.posture, 0))

    async def before_move(self, robot: str, posture: int) -> None:
        step = self.steps.get(robot, {}).get(posture)
        if step is None or not step.take:
            return
        await self.interlock.take(robot, step.take)
        now = time.monotonic()
        self.log += [(now, robot, "take", z) for z in step.take]

    def after_move(self, robot: str, posture: int) -> None:
        step = self.steps.get(robot, {}).get(posture)
        if step is not None and step.give:
            self._give(robot, step.give)

    def give_all(self, robot: str) -> None:
        """Every zone `robot` still holds (its run ended, whichever way)."""
        held = sorted(z for z, r in self.interlock.holders.items() if r == robot)
        if held:
            self._give(robot, held)

    def _give(self, robot: str, zones: Iterable[str]) -> None:
        zones = [z for z in zones if self.interlock.holders.get(z) == robot]
        now = time.monotonic()
        self.log += [(now, robot, "give", z) for z in zones]
        self.interlock.give(robot, zones)


@dataclass(frozen=True)
class ZonePlanFile:
    """A zone plan as loaded: zone name -> robots sharing it; robot -> posture -> lock step
    (in visiting order)."""

    zones: dict[str, tuple[str, ...]]
    steps: dict[str, dict[int, LockStep]]

    def guard(self) -> ZoneGuard:
        """A fresh guard (one per cycle: its interlock and log start empty)."""
        interlock = ZoneInterlock(self.zones)
        return ZoneGuard(interlock, {r: dict(s) for r, s in self.steps.items()})


def load_zone_plan(path: str | Path) -> ZonePlanFile:
    """Read and check a zone plan file (see the module docstring); ValueError naming the key."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{path}: {exc}") from None
    if data.get("schema_version") != 1:
        raise ValueError(f"{path}: schema_version: expected 1, got {data.get('schema_version')!r}")
    try:
        zones = {str(z["name"]): tuple(str(r) for r in z["robots"]) for z in data["zones"]}
        steps: dict[str, dict[int, LockStep]] = {}
        for i, robot in enumerate(data["robots"]):
            name = str(robot["name"])
            steps[name] = {}
            for j, st in enumerate(robot["steps"]):
                where = f"robots[{i}].steps[{j}]"
                step = LockStep(tuple(st["take"]), tuple(st["give"]))
                unknown = set(step.take + step.give) - set(zones)
                if unknown:
                    raise ValueError(f"{path}: {where}: unknown zones {sorted(unknown)}")
                if name not in {r for z in step.take for r in zones[z]} and step.take:
                    raise ValueError(f"{path}: {where}: {name} takes a zone it does not share")
                steps[name][int(st["posture"])] = step
    except KeyError as exc:
        raise ValueError(f"{path}: missing key {exc.args[0]!r}") from None
    return ZonePlanFile(zones, steps)
