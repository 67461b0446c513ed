"""The drift-check run: each robot measures its reference artefact's hole `repeats` times
through the real drivers and its active calibration, and the checks are stored and judged
(`station.quality.drift_monitor`).

One robot at a time (the artefact postures are outside the zone plan): per repeat the robot
first leaves for its first measuring posture, then approaches the artefact posture again, so
the scatter holds its repeatability. A robot without an active calibration, or whose hole was
not measured, fails the run after the others were checked (RunFailed names each).
"""

from __future__ import annotations

import logging
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

from station.assembly import RobotSetup
from station.clock import utc_now
from station.config import CycleSection, DriftArtefact
from station.daemon.cycle import measure_robot
from station.daemon.sequencer import RunFailed
from station.features import Feature
from station.quality.drift_monitor import DriftMonitor
from station.quality.thermal import Temperatures

log = logging.getLogger(__name__)


def artefact_feature(a: DriftArtefact) -> Feature:
    """The artefact's hole as a feature of its robot at its posture (the tolerance is unused:
    a drift check compares with its reference, never with the drawing)."""
    return Feature(
        id=a.posture,
        name=f"DRIFT-{a.robot}",
        kind="hole",
        nominal_mm=a.centre_w_mm,
        normal=a.normal,
        diameter_mm=a.diameter_mm,
        tolerance_mm=5.0,
        normal_tolerance_mm=5.0,
        robot=a.robot,
        posture=a.posture,
    )


async def measure_artefact(
    setup: RobotSetup, artefact: DriftArtefact, away_posture: int, repeats: int, cfg: CycleSection
) -> list[list[float]]:
    """The hole centre (W, mm) of each repeat; RunFailed when one is not measured."""
    hole = artefact_feature(artefact)
    points = []
    for k in range(repeats):
        await setup.drivers.motion.move_to(away_posture, cfg.move_timeout_s)
        [result] = await measure_robot(setup, [hole], cfg, lambda _r: None)
        if result["measured_w_mm"] is None:
            raise RunFailed(f"{artefact.robot}: repeat {k + 1}: {result['reason']}")
        points.append(result["measured_w_mm"])
    return points


@dataclass
class DriftRun:
    """One drift check of `robots` (see the module docstring); `on_check(check, alarm)` after
    each robot's stored check."""

    run_id: str
    robots: list[str]
    setups: dict[str, RobotSetup]
    artefacts: dict[str, DriftArtefact]
    away_postures: dict[str, int]
    repeats: int
    cfg: CycleSection
    monitor: DriftMonitor
    trigger: str
    on_check: Callable[[dict[str, Any], bool], None]
    # the PLC's temperatures, read once per check: each robot's calibration at the cell
    # temperature (RobotSetup.at); None: as calibrated, stated nowhere
    temperatures: Callable[[], Awaitable[Temperatures]] | None = None

    @property
    def label(self) -> str:
        return f"drift check {self.run_id}"

    @property
    def aborted(self) -> str:
        return f"drift check {self.run_id} aborted"

    @property
    def unsafe(self) -> str:
        return ""  # its robots end in the cycle's zone plan (parked or outside every zone)

    def abort(self) -> None:
        """Nothing to cancel beside the task (a robot stops where its move ends)."""

    async def run(self) -> str:
        failed = []
        done = []
        temps = None if self.temperatures is None else await self.temperatures()
        for robot in self.robots:
            setup = self.setups[robot] if temps is None else self.setups[robot].at(temps)
            if setup.poses is None:
                failed.append(f"{robot}: {setup.unusable or 'no active calibration'}")
                continue
            try:
                points = await measure_artefact(
                    setup,
                    self.artefacts[robot],
                    self.away_postures[robot],
                    self.repeats,
                    self.cfg,
                )
            except RunFailed as exc:
                failed.append(str(exc))
                continue
            check, alarm = self.monitor.record(
                robot, setup.calibration, points, utc_now(), self.trigger
            )
            log.info(
                "drift %s: %s %.4f mm (threshold %.3f)",
                robot,
                check["kind"],
                check["drift_mm"],
                check["threshold_mm"],
            )
            self.on_check(check, alarm)
            done.append(f"{robot} {check['drift_mm']:.3f} mm")
        if failed:
            raise RunFailed(f"{self.label}: " + "; ".join(failed))
        return f"{self.label} done: " + ", ".join(done)
