"""Coverage of the per-feature U95 on the simulated station: the actual error inside U95?

Run: .venv/bin/python -m bench.bench_uncertainty [--bodies 3] [--calibrations 1]
     [--world config/sim/world.toml] [--methods posture,kinematic_compensated]
     [--identify-harmonics S,L,U] [--json PATH]

Per method (1 = "posture", 2c = "kinematic_compensated"), `--calibrations` times: every robot
calibrated through the real drivers (bench/harness.py), then `--bodies` bodies measured by the
daemon's cycle, which publishes `U95_mm` with every measured feature
(station/quality/feature_uncertainty.py). The actual error is read from the world's truth (the
station never reads it): 3D for holes, along the true normal for surface points, as U95 is
stated. Keys per method m (method1, method2c):

- `m_coverage`: fraction of measured features with |error| ≤ U95 (goal 0.93-0.97);
  `m_coverage_holes`, `m_coverage_surface`; `m_coverage_min_over_calibrations` / `_max_`: the
  spread between calibrations (a calibration's error is shared by all features of a robot, so
  one calibration gives few independent draws of it); `m_features` (count);
- `m_U95_median_mm`, `m_error_median_mm`, `m_error_max_mm`; `m_scale_for_95`: the factor U95
  would need for 95 % coverage (the 95 % quantile of error / U95; 1 when the budget is right);
  `m_u_calibration_robot_median_mm`, `m_u_sensor_median_mm`;
- `m_uncertainty_ms_median` / `_max`: wall time of U per posture in the cycle (a worker thread
  that waits for the GIL while the vision threads run), the first body included (it computes
  the per-posture part); `m_uncertainty_ms_median_later`: bodies after the first;
  `m_uncertainty_cpu_ms_per_feature_first` / `_later`: CPU per feature, measured apart after
  the last body (a fresh per-robot object, then again with its per-posture part cached).

`--check-sensor-on-target` instead checks one term against the truth: method 1's H_g_s
(sphere plate, keys, the arm's nests; shared by all postures of a robot) at every feature's
point in S, keys `method1_H_g_s_error_rms_mm` (true error, 3D RMS over all features) and
`method1_H_g_s_predicted_rms_mm` (√ of the mean trace of its stored covariance there).

`--check-robot` checks method 1's robot term against the world (no calibration, no station):
per feature, the world's robot at the feature's measuring posture (config/sim/programs.toml)
is stopped `ROBOT_DRAWS` times with its joint noise (encoder-seen and hidden parts, both
unseen by method 1, which ignores the joints read) and the feature's point (its nominal, fixed
in S) followed in W; keys `method1_robot_true_rms_mm` (3D RMS over the features of the
difference of two stops, calibration and measurement: √(2 · mean trace)),
`method1_robot_hidden_rms_mm` (the same with the hidden part only),
`method1_robot_predicted_rms_mm` (the budget's √(3 · 2 (RP / 3.62)²)) and
`method1_robot_true_RP_mm` (the world's ISO 9283 RP at the feature points, one stop, as
3.62 σ per axis: what the robot model file's `repeatability_mm` would have to say).
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.common import parser, report
from bench.harness import ROOT, BenchStation, feature_errors
from station.calibration.covariance import skew
from station.geometry import invert, transform_points
from station.quality.feature_uncertainty import ChainUncertainty
from station.quality.uncertainty import coverage

KEYS = {"posture": "method1", "kinematic_compensated": "method2c"}
ROBOT_DRAWS = 200


async def run_method(
    method: str, bodies: int, calibrations: int, world: Path, harmonics: str = ""
) -> dict[str, float]:
    key = KEYS[method]
    async with BenchStation(time_scale=0.001, bodies=bodies * calibrations, world=world) as st:
        robots = [r.name for r in st.config.robots]
        cell = None
        if harmonics and method == "kinematic_compensated":  # the harmonic model class
            joints = harmonics.split(",")
            models = {
                r: m.replace(identify_harmonics=tuple(j in joints for j in m.joint_names))
                for r, m in st.station.cell.models.items()
            }
            cell = dataclasses.replace(st.station.cell, models=models)
        errors, U, kinds, u_cal, u_sen, ms, ms_later, per_cal = [], [], [], [], [], [], [], []
        cycle = 0
        for _ in range(calibrations):
            await st.calibrate(method, robots, cell)  # fresh instrument and robot noise each time
            setups = st.setups()  # one setup per robot for all its bodies, as the daemon's
            st.setups = lambda robots=None, s=setups: s  # type: ignore[method-assign]
            e_cal, u_cal_run = [], []
            for body in range(bodies):
                cycle += 1
                result, truth = await st.measure(cycle)
                errs = feature_errors(result, truth)
                for f in result["features"]:
                    if f["id"] not in errs or f.get("U95_mm") is None:
                        continue
                    e_cal.append(errs[f["id"]])
                    u_cal_run.append(f["U95_mm"])
                    kinds.append(f["kind"])
                    u_cal.append(f["uncertainty"]["u_calibration_robot_mm"])
                    u_sen.append(f["uncertainty"]["u_sensor_mm"])
                    ms.append(f["timing_ms"]["uncertainty"])
                    if body > 0:
                        ms_later.append(f["timing_ms"]["uncertainty"])
            errors += e_cal
            U += u_cal_run
            per_cal.append(coverage(e_cal, u_cal_run))
            del st.setups  # back to the harness's own
        cpu_first, cpu_later = cpu_per_feature(st, setups, result)
        e, u, k = np.array(errors), np.array(U), np.array(kinds)
        hole = k == "hole"
        out = {
            f"{key}_coverage": coverage(e, u),
            f"{key}_coverage_holes": coverage(e[hole], u[hole]) if hole.any() else float("nan"),
            f"{key}_coverage_surface": coverage(e[~hole], u[~hole])
            if (~hole).any()
            else float("nan"),
            f"{key}_coverage_min_over_calibrations": min(per_cal),
            f"{key}_coverage_max_over_calibrations": max(per_cal),
            f"{key}_features": float(len(e)),
            f"{key}_U95_median_mm": float(np.median(u)),
            f"{key}_error_median_mm": float(np.median(e)),
            f"{key}_error_max_mm": float(np.max(e)),
            f"{key}_scale_for_95": float(np.quantile(e / u, 0.95)),
            f"{key}_u_calibration_robot_median_mm": float(np.median(u_cal)),
            f"{key}_u_sensor_median_mm": float(np.median(u_sen)),
            f"{key}_uncertainty_ms_median": float(np.median(ms)),
            f"{key}_uncertainty_ms_max": float(np.max(ms)),
            f"{key}_uncertainty_cpu_ms_per_feature_first": cpu_first,
            f"{key}_uncertainty_cpu_ms_per_feature_later": cpu_later,
        }
        if ms_later:
            out[f"{key}_uncertainty_ms_median_later"] = float(np.median(ms_later))
        return out


def cpu_per_feature(
    st: BenchStation, setups: dict[str, Any], result: dict[str, Any]
) -> tuple[float, float]:
    """CPU ms per feature of U, off the cycle (nothing else running): a fresh ChainUncertainty
    per robot (its per-posture part computed: the first body) and the same again (cached)."""
    fresh = {
        name: ChainUncertainty(name, st.calibrations.active(name).record, u.repeatability_mm)
        for name, s in setups.items()
        if (u := s.uncertainty) is not None
    }
    measured = [f for f in result["features"] if f.get("U95_mm") is not None]
    out = []
    for _ in range(2):
        t0 = time.process_time()
        for f in measured:
            feature = st.features.by_id[f["id"]]
            H_w_s = setups[f["robot"]].poses(feature.posture, np.radians(f["joints_deg"]))
            fresh[f["robot"]].feature(feature, H_w_s, np.radians(f["joints_deg"]), f)
        out.append(1e3 * (time.process_time() - t0) / max(len(measured), 1))
    return out[0], out[1]


async def check_sensor_on_target(world: Path) -> dict[str, float]:
    """Method 1's H_g_s (sphere plate, keys, the arm's nests) against the world's truth: per
    robot the error of inv(H_k_g) · H_k_s at each of its features' points in S against the
    stored covariance of H_g_s there (one calibration, no body)."""
    async with BenchStation(time_scale=0.001, bodies=1, world=world) as st:
        robots = [r.name for r in st.config.robots]
        record, _ = await st.calibrate("posture", robots)
        w = st.cell.world
        sq, pred = [], []
        for robot in robots:
            r = record["robots"][robot]
            H_true = invert(w.H_k_g) @ w.robot(robot).H_k_s
            H_cal = np.array(r["H_g_s"])
            cov = np.array(record["covariance"]["robots"][robot]["H_g_s"])
            for f in st.features.for_robot(robot):
                H_w_s = np.array(r["postures"][str(f.posture)]["H_w_s"])
                p_s = transform_points(invert(H_w_s), f.nominal)
                e = transform_points(H_cal, p_s) - transform_points(H_true, p_s)
                J = np.hstack([-skew(p_s), np.eye(3)])
                sq.append(float(e @ e))
                pred.append(float(np.trace(J @ cov @ J.T)))
        return {
            "method1_H_g_s_error_rms_mm": float(np.sqrt(np.mean(sq))),
            "method1_H_g_s_predicted_rms_mm": float(np.sqrt(np.mean(pred))),
        }


def check_robot(world_file: Path) -> dict[str, float]:
    """Method 1's robot term against the world's joint noise (module docstring)."""
    from sim_devices.cell import load_programs
    from sim_devices.world import World
    from station.features import load_features
    from station.kinematics.model_config import load_robot_config
    from station.quality.feature_uncertainty import RP_PER_SIGMA

    world = World.from_file(world_file)
    programs = load_programs(world_file.parent / "programs.toml")
    features = load_features(ROOT / "config/features.toml")
    rp = load_robot_config(ROOT / "config/robots/up50n.toml").robot.repeatability_mm
    rng = np.random.default_rng(17)
    both, hidden = [], []
    for name, r in world.robots.items():
        sigma_all = np.radians(np.hypot(r.config.encoder_sigma_deg, r.config.hidden_sigma_deg))
        sigma_hidden = np.radians(r.config.hidden_sigma_deg)
        for f in features.for_robot(name):
            q = r.truth.nominal.joints_from_controller(np.radians(programs[name][f.posture]))
            r.q_link_rad = q
            p_s = transform_points(invert(world.H_w_s(name)), f.nominal)
            for sigma, out in ((sigma_all, both), (sigma_hidden, hidden)):
                P = []
                for _ in range(ROBOT_DRAWS):
                    r.q_link_rad = q + rng.normal(0.0, sigma, len(q))
                    P.append(transform_points(world.H_w_s(name), p_s))
                out.append(float(np.trace(np.cov(np.array(P).T))))
            r.q_link_rad = q
    sigma_axis = (rp or 0.0) / RP_PER_SIGMA
    return {
        "method1_robot_true_rms_mm": float(np.sqrt(2 * np.mean(both))),
        "method1_robot_hidden_rms_mm": float(np.sqrt(2 * np.mean(hidden))),
        "method1_robot_predicted_rms_mm": float(np.sqrt(3 * 2 * sigma_axis**2)),
        "method1_robot_true_RP_mm": float(RP_PER_SIGMA * np.sqrt(np.mean(both) / 3)),
        "features": float(len(both)),
    }


async def run(
    bodies: int, calibrations: int, methods: list[str], world: Path, harmonics: str = ""
) -> dict[str, float]:
    out: dict[str, float] = {"bodies": float(bodies), "calibrations": float(calibrations)}
    for method in methods:
        out |= await run_method(method, bodies, calibrations, world, harmonics)
    return out


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--bodies", type=int, default=3, help="bodies per calibration")
    p.add_argument("--calibrations", type=int, default=1, help="calibrations per method")
    p.add_argument("--methods", default="posture,kinematic_compensated")
    p.add_argument(
        "--check-sensor-on-target",
        action="store_true",
        help="only: method 1's H_g_s against the truth (one calibration, no body)",
    )
    p.add_argument(
        "--check-robot",
        action="store_true",
        help="only: method 1's robot term against the world's joint noise (no station)",
    )
    p.add_argument("--world", type=Path, default=ROOT / "config/sim/world.toml", help="world file")
    p.add_argument(
        "--identify-harmonics",
        default="",
        metavar="JOINTS",
        help="2c also identifies these joints' angle harmonics, e.g. S,L,U (in its covariance)",
    )
    args = p.parse_args()
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in KEYS]
    if unknown:
        p.error(f"--methods: {unknown} not among {list(KEYS)}")
    logging.basicConfig(level=logging.WARNING)
    logging.getLogger("can.interfaces.socketcand").setLevel(logging.ERROR)
    logging.getLogger("drivers.base").setLevel(logging.ERROR)
    if args.check_robot:
        figures = check_robot(args.world)
    elif args.check_sensor_on_target:
        figures = asyncio.run(check_sensor_on_target(args.world))
    else:
        figures = asyncio.run(
            run(args.bodies, args.calibrations, methods, args.world, args.identify_harmonics)
        )
    report("bench_uncertainty (simulated station, real drivers)", figures, args.json)


if __name__ == "__main__":
    main()
