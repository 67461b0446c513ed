"""Drift check on the reference artefacts (issue 17 item 4): does it fire when the station has
drifted and stay quiet when it has not?

On the simulated station (the realistic world, the real drivers): each robot is calibrated
with its configured method (r1: posture, r3: kinematic_compensated by default), its first
drift check is the reference, then three scenarios, each with a fresh reference:
- noise: the world's clock held at the reference time (no thermal change), `--noise` checks:
  every drift is the check's own scatter; the alarms counted are false alarms;
- step: the robot's base settled by 0.1 mm (`--step-mm`) along each of ±x, ±y, ±z after the
  reference, the clock held: the checks until the alarm (at most `--max-checks`);
- thermal: the realistic world's shift after the calibration: the clock advanced by `--dt-h`
  between checks for `--hours` (arm warm-up 3 K with τ 1 h, cell +0.25 K/h, link growth and
  zero drift as config/sim/world.toml has them): the drift over time and when it alarms. Each
  robot is calibrated at `--calibrate-at-h` of the shift (0: the arms cold; 3: nearly warm).
  The shift is run twice from the same reference time: as calibrated (`thermal_…`) and with
  the calibration brought to the PLC's cell temperature (`thermal_compensated_…`, docs/quality.md
  "Robot thermal compensation"; method 1 has no model to scale, so it stays as calibrated).
The noise and step scenarios run compensated (the station as the daemon runs it).
Settings from config/station.toml [quality.drift] (threshold, consecutive, repeats).
`--world PATH` another world file; `--methods r1=kinematic_compensated,...` instead of the
robots' configured methods.

    .venv/bin/python -m bench.bench_drift --json var/bench/drift.json
"""

from __future__ import annotations

import asyncio
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.common import parser, report
from bench.harness import BenchStation
from station.daemon.cycle import read_temperatures
from station.daemon.drift import DriftRun
from station.quality.drift import DriftSettings
from station.quality.drift_monitor import DriftMonitor

AXES = {
    "+x": (1, 0, 0),
    "-x": (-1, 0, 0),
    "+y": (0, 1, 0),
    "-y": (0, -1, 0),
    "+z": (0, 0, 1),
    "-z": (0, 0, -1),
}


class Checker:
    """Drift checks of one robot on the bench station, each scenario with a fresh monitor."""

    def __init__(self, st: BenchStation, robot: str, settings: DriftSettings, tmp: Path) -> None:
        self.st, self.robot, self.settings, self.tmp = st, robot, settings, tmp
        dq = st.config.quality.drift
        self.artefact = {a.robot: a for a in dq.artefacts}[robot]
        self.repeats = dq.repeats
        self.away = st.features.for_robot(robot)[0].posture
        self.monitor: DriftMonitor | None = None
        self.fresh_count = 0
        self.compensate = True  # the calibration at the PLC's cell temperature

    def fresh(self) -> None:
        self.fresh_count += 1
        self.monitor = DriftMonitor(self.tmp / f"{self.robot}-{self.fresh_count}", self.settings)

    async def check(self) -> tuple[dict[str, Any], bool]:
        out: list[tuple[dict[str, Any], bool]] = []
        assert self.monitor is not None
        run = DriftRun(
            f"bench-{self.robot}",
            [self.robot],
            self.st.setups([self.robot]),
            {self.robot: self.artefact},
            {self.robot: self.away},
            self.repeats,
            self.st.config.cycle,
            self.monitor,
            "bench",
            lambda check, alarm: out.append((check, alarm)),
            (lambda: read_temperatures(self.st.drivers.plc)) if self.compensate else None,
        )
        await run.run()
        return out[0]


async def noise(c: Checker, n: int) -> dict[str, Any]:
    world = c.st.cell.world
    c.fresh()
    t_ref = world.clock_s
    await c.check()
    drifts, alarms, beyond = [], 0, 0
    for _ in range(n):
        world.clock_s = t_ref
        check, alarm = await c.check()
        drifts.append(check["drift_mm"])
        alarms += alarm
        beyond += check["beyond"]
    d = np.array(drifts)
    return {
        "checks": n,
        "false_alarms": alarms,
        "beyond": beyond,
        "drift_mean_mm": float(d.mean()),
        "drift_p95_mm": float(np.percentile(d, 95)),
        "drift_max_mm": float(d.max()),
    }


async def step(c: Checker, step_mm: float, max_checks: int) -> dict[str, Any]:
    world = c.st.cell.world
    to_alarm, seen = {}, {}
    for name, axis in AXES.items():
        c.fresh()
        t_ref = world.clock_s
        await c.check()
        shift = step_mm * np.array(axis, float)
        world.settle_base(c.robot, shift)
        try:
            for k in range(1, max_checks + 1):
                world.clock_s = t_ref
                check, alarm = await c.check()
                seen.setdefault(name, []).append(check["drift_mm"])
                if alarm:
                    to_alarm[name] = k
                    break
        finally:
            world.settle_base(c.robot, -shift)
    found = [to_alarm[a] for a in AXES if a in to_alarm]
    return {
        "directions": len(AXES),
        "detected": len(found),
        "checks_to_alarm_max": max(found) if found else None,
        "checks_to_alarm": to_alarm,
        "drift_mm": seen,
    }


async def thermal(c: Checker, hours: float, dt_h: float, t0: float) -> dict[str, Any]:
    """The shift from cell time t0 (s): the reference check there, then every dt_h."""
    world = c.st.cell.world
    c.fresh()
    world.clock_s = t0
    await c.check()
    series, first_alarm_h = [], None
    for k in range(1, round(hours / dt_h) + 1):
        world.clock_s = t0 + 3600.0 * k * dt_h
        check, alarm = await c.check()
        series.append(
            {
                "h": k * dt_h,
                "arm_c": world.arm_temperature_c(),
                "cell_c": world.cell_temperature_c(),
                "drift_mm": check["drift_mm"],
                "beyond": check["beyond"],
            }
        )
        if alarm and first_alarm_h is None:
            first_alarm_h = k * dt_h
    return {
        "start_h": t0 / 3600.0,
        "first_alarm_h": first_alarm_h,
        "series": series,
    }


async def run(args: Any) -> tuple[dict[str, float], dict[str, Any]]:
    figures: dict[str, float] = {}
    detail: dict[str, Any] = {}
    tmp = Path(tempfile.mkdtemp(prefix="bench-drift-"))
    async with BenchStation(time_scale=args.time_scale, bodies=1, world=args.world) as st:
        dq = st.config.quality.drift
        settings = DriftSettings(dq.threshold_mm, dq.consecutive)
        methods = {r.name: r.calibration_method for r in st.config.robots} | args.methods
        for robot in args.robots:
            # each robot calibrated at the same hour of the shift (the scenarios before it
            # moved the clock on): the arms' warm-up then runs from that hour
            st.cell.world.clock_s = 3600.0 * args.calibrate_at_h
            _, wall = await st.calibrate(methods[robot], [robot])
            c = Checker(st, robot, settings, tmp)
            out = {"method": methods[robot], "calibration_wall_s": wall}
            out["noise"] = await noise(c, args.noise)
            out["step"] = await step(c, args.step_mm, args.max_checks)
            t0 = st.cell.world.clock_s
            c.compensate = False
            out["thermal"] = await thermal(c, args.hours, args.dt_h, t0)
            c.compensate = True
            out["thermal_compensated"] = await thermal(c, args.hours, args.dt_h, t0)
            detail[robot] = out
            n, s, t = out["noise"], out["step"], out["thermal"]
            tc = out["thermal_compensated"]
            figures[f"{robot}.noise_false_alarms"] = n["false_alarms"]
            figures[f"{robot}.noise_checks"] = n["checks"]
            figures[f"{robot}.noise_drift_p95_mm"] = n["drift_p95_mm"]
            figures[f"{robot}.noise_drift_max_mm"] = n["drift_max_mm"]
            figures[f"{robot}.step_detected"] = s["detected"]
            figures[f"{robot}.step_directions"] = s["directions"]
            figures[f"{robot}.step_checks_to_alarm_max"] = s["checks_to_alarm_max"] or -1
            figures[f"{robot}.thermal_first_alarm_h"] = t["first_alarm_h"] or -1
            figures[f"{robot}.thermal_max_drift_mm"] = max(p["drift_mm"] for p in t["series"])
            figures[f"{robot}.thermal_compensated_first_alarm_h"] = tc["first_alarm_h"] or -1
            figures[f"{robot}.thermal_compensated_max_drift_mm"] = max(
                p["drift_mm"] for p in tc["series"]
            )
        detail["settings"] = {
            "threshold_mm": dq.threshold_mm,
            "consecutive": dq.consecutive,
            "repeats": dq.repeats,
            "robots": args.robots,
            "noise": args.noise,
            "step_mm": args.step_mm,
            "max_checks": args.max_checks,
            "hours": args.hours,
            "dt_h": args.dt_h,
            "calibrate_at_h": args.calibrate_at_h,
            "world": str(args.world) if args.world else "config/sim/world.toml",
            "methods": {r: methods[r] for r in args.robots},
        }
    return figures, detail


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--robots", default="r1,r3", help="comma-separated (r1,r3)")
    p.add_argument("--noise", type=int, default=20, help="checks without drift (20)")
    p.add_argument("--step-mm", type=float, default=0.1, help="injected base settling (0.1)")
    p.add_argument("--max-checks", type=int, default=5, help="checks to find the step (5)")
    p.add_argument("--hours", type=float, default=8.0, help="shift after the calibration (8)")
    p.add_argument("--dt-h", type=float, default=0.5, help="hours between thermal checks")
    p.add_argument(
        "--calibrate-at-h", type=float, default=0.0, help="hour of the shift (0: arms cold)"
    )
    p.add_argument("--time-scale", type=float, default=0.001)
    p.add_argument("--world", type=Path, default=None, help="world file (config/sim/world.toml)")
    p.add_argument(
        "--methods", default="", help="robot=method,... instead of the configured methods"
    )
    args = p.parse_args()
    args.robots = args.robots.split(",")
    args.methods = dict(m.split("=", 1) for m in args.methods.split(",") if m)
    t0 = time.perf_counter()
    figures, detail = asyncio.run(run(args))
    detail["wall_s"] = time.perf_counter() - t0
    report("bench_drift", figures, args.json, detail)


if __name__ == "__main__":
    main()
