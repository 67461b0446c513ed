"""The simulated cell's own check of the interference zones between neighbouring robots.

A zone is a box in W (mm) shared by some robots (`[[zones]]` of config/sim/motion.toml, beside
the world file); a robot is in it while its true flange point comes within `clearance_mm` of the
box. From each move the sim controller starts (its joint trajectory: from where the joints are,
smoothstep in joint space to the target, known in full at the start), `ZoneWatch` computes when
the robot is in each of its zones (the path sampled at `samples` points, a sample standing for
the time around it), and while it stands at a posture it is in the zones of that posture until
its next move starts. Two robots in one zone at once is a violation: counted once per pair of
stays, logged with the zone, the robots and the time, and readable as `violations`. Nothing here
asks the station: the geometry is the world's truth, the times are the controllers'.
"""

from __future__ import annotations

import logging
import math
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

# A stay that ended before a check has been compared with every stay there is; a stay added
# later begins at its move's start, after that check: so it is dropped after a check, with this
# margin for events handled a little out of order.
HISTORY_S = 1.0


@dataclass(frozen=True)
class SimZone:
    """A box in W (`lo_mm`..`hi_mm`) that `robots` share; in it within `clearance_mm`."""

    name: str
    robots: tuple[str, ...]
    lo_mm: np.ndarray
    hi_mm: np.ndarray
    clearance_mm: float

    def holds(self, p_w_mm: np.ndarray) -> bool:
        """Whether the point (3,) in W comes within clearance of the box."""
        outside = np.maximum(self.lo_mm - p_w_mm, 0.0) + np.maximum(p_w_mm - self.hi_mm, 0.0)
        return bool(np.linalg.norm(outside) <= self.clearance_mm)


def load_zones(path: Path) -> list[SimZone]:
    """`[[zones]]` of a motion file (name, robots, x_mm/y_mm/z_mm = [min, max], clearance_mm);
    ValueError naming the zone and key."""
    data = tomllib.loads(path.read_text())
    zones = []
    for i, item in enumerate(data.get("zones", [])):
        where = f"{path}: zones[{i}]"
        try:
            ranges = [[float(v) for v in item[k]] for k in ("x_mm", "y_mm", "z_mm")]
            zone = SimZone(
                str(item["name"]),
                tuple(str(r) for r in item["robots"]),
                np.array([r[0] for r in ranges]),
                np.array([r[1] for r in ranges]),
                float(item["clearance_mm"]),
            )
        except KeyError as exc:
            raise ValueError(f"{where}: missing key {exc.args[0]!r}") from None
        if any(len(r) != 2 or r[0] > r[1] for r in ranges):
            raise ValueError(f"{where}: x_mm, y_mm, z_mm must each be [min, max]")
        if len(zone.robots) < 2 or not zone.clearance_mm >= 0:
            raise ValueError(f"{where}: needs two robots or more and clearance_mm >= 0")
        zones.append(zone)
    return zones


@dataclass
class Stay:
    """A robot in a zone from `t0` to `t1` (monotonic s; inf: still there)."""

    robot: str
    zone: str
    t0: float
    t1: float = math.inf


FlangePoints = Callable[[str, np.ndarray], np.ndarray]
"""(robot, N controller joint vectors (N, 6), deg) -> the true flange points in W (N, 3), mm."""


class ZoneWatch:
    """Counts the times two robots are in one zone at once (see the module docstring)."""

    def __init__(self, zones: Sequence[SimZone], flange_w_mm: FlangePoints, samples: int = 24):
        if samples < 2:
            raise ValueError(f"samples: at least 2, got {samples}")
        self.zones = list(zones)
        self._flange = flange_w_mm
        self._samples = samples
        self._stays: list[Stay] = []
        self._counted: set[tuple[int, int]] = set()
        self.violations = 0
        self.stays = 0  # stays in a zone so far (a check that could not fail would show 0)
        self.log: list[dict[str, Any]] = []  # one entry per violation

    def _zones_of(self, robot: str) -> list[SimZone]:
        return [z for z in self.zones if robot in z.robots]

    def _add(self, stay: Stay) -> None:
        self._stays.append(stay)
        self.stays += 1

    def moved(
        self,
        robot: str,
        q_from_deg: np.ndarray,
        q_to_deg: np.ndarray,
        t_start: float,
        t_move_end: float,
    ) -> None:
        """A move starts (controller joints, smoothstep from `q_from_deg` at `t_start` to
        `q_to_deg` at `t_move_end`): the robot's stay at its posture ends, those along the
        path and at the target begin."""
        self._end_stays(robot, t_start)
        zones = self._zones_of(robot)
        if not zones:
            return
        u = np.linspace(0.0, 1.0, self._samples)
        s = u * u * (3.0 - 2.0 * u)
        points = self._flange(robot, q_from_deg + s[:, None] * (q_to_deg - q_from_deg))
        half = 0.5 * (t_move_end - t_start) / (self._samples - 1)
        times = t_start + u * (t_move_end - t_start)
        for zone in zones:
            inside = [zone.holds(p) for p in points]
            k = 0
            while k < len(inside):
                if not inside[k]:
                    k += 1
                    continue
                j = k
                while j + 1 < len(inside) and inside[j + 1]:
                    j += 1
                end = math.inf if j == len(inside) - 1 else times[j] + half
                self._add(Stay(robot, zone.name, max(t_start, times[k] - half), end))
                k = j + 1
        self.check(t_start)

    def stands(self, robot: str, q_deg: np.ndarray, t: float) -> None:
        """The robot stands at `q_deg` from `t` (placed there at the start, or its move stopped
        short by an alarm): the stays of the rest of a path are cut at `t`."""
        for stay in self._stays:
            if stay.robot == robot and stay.t1 > t:
                if stay.t0 > t:
                    stay.t1 = stay.t0  # not reached: empty
                else:
                    stay.t1 = t
        p = self._flange(robot, np.asarray(q_deg, float)[None, :])[0]
        for zone in self._zones_of(robot):
            if zone.holds(p):
                self._add(Stay(robot, zone.name, t))
        self.check(t)

    def _end_stays(self, robot: str, t: float) -> None:
        for stay in self._stays:
            if stay.robot == robot and stay.t1 == math.inf:
                stay.t1 = max(stay.t0, t)

    def check(self, now: float) -> int:
        """Count the overlaps of two robots' stays in one zone that have begun by `now`;
        returns the violations so far."""
        stays = self._stays
        for a in range(len(stays)):
            sa = stays[a]
            for b in range(a + 1, len(stays)):
                sb = stays[b]
                if sa.zone != sb.zone or sa.robot == sb.robot:
                    continue
                t0, t1 = max(sa.t0, sb.t0), min(sa.t1, sb.t1)
                if t0 < t1 and t0 <= now and (id(sa), id(sb)) not in self._counted:
                    self._counted.add((id(sa), id(sb)))
                    self.violations += 1
                    entry = {"zone": sa.zone, "robots": sorted((sa.robot, sb.robot)), "t": t0}
                    self.log.append(entry)
                    log.warning(
                        "zone %s: %s and %s in it at once (t %.3f)",
                        sa.zone,
                        sa.robot,
                        sb.robot,
                        t0,
                    )
        self._prune(now)
        return self.violations

    def _prune(self, now: float) -> None:
        keep = [s for s in self._stays if s.t1 > now - HISTORY_S]
        if len(keep) != len(self._stays):
            kept = {id(s) for s in keep}
            self._counted = {p for p in self._counted if p[0] in kept and p[1] in kept}
            self._stays = keep
