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

`--check-chain` (alias `--check-sensor-on-target`) instead checks each term of method 1's
covariance against the truth, `--calibrations` method-1 calibrations, no body: at every
feature's point, the calibrated transform of one term (the others true) against the world's,
3D RMS over all features (`method1_<term>_error_rms_mm`) against √ of the mean trace of the
term's covariance there (`method1_<term>_predicted_rms_mm`), and their `_ratio` (1 when the
term is right). Terms: `body_frame` (H_w_t, fiducials), `target_nests` (H_t_g(j), the
tracker's nests with the robot at posture j, against the target's true pose at those very
shots), `H_g_s` (the bench chain) and each of its four measurements alone (`H_a_s`,
`H_a_k_sensor`, `H_a_g`, `H_a_k_target`), and `chain`: the stored H_w_s(j) against the true
target pose at its shots times the true H_g_s (the whole calibration, the robot's later
stops left out).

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

from bench.bench_method1_chain import BENCH_PIECES, true_bench_pieces
from bench.common import parser, report
from bench.harness import ROOT, BenchStation, feature_errors
from station.calibration.covariance import (
    fiducial_covariance,
    residual_sigma,
    sensor_on_target_covariance,
    sensor_on_target_pieces,
    skew,
    target_nests_covariance,
)
from station.calibration.method1 import sensor_on_target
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


CHAIN_TERMS = ("body_frame", "target_nests", "H_g_s", *BENCH_PIECES, "chain")


async def check_chain(world: Path, calibrations: int) -> dict[str, float]:
    """Each term of method 1's covariance against the world's truth at the time it was
    measured (module docstring): `calibrations` calibrations, no body."""
    async with BenchStation(time_scale=0.001, bodies=1, world=world) as st:
        robots = [r.name for r in st.config.robots]
        w = st.cell.world
        seen = _TargetPoses(w)
        sq: dict[str, list[float]] = {t: [] for t in CHAIN_TERMS}
        pred: dict[str, list[float]] = {t: [] for t in CHAIN_TERMS}
        for _ in range(calibrations):
            seen.clear()
            record, _ = await st.calibrate("posture", robots)
            cell = st.station.calibration_cell()
            H_w_t = np.array(record["H_w_t"])
            cov_w_t = fiducial_covariance(H_w_t, record["fiducial_residuals_mm"], cell)
            sigma_plate = residual_sigma(
                r["plate_residuals_mm"].values() for r in record["robots"].values()
            )
            for k, robot in enumerate(sorted(robots)):
                r, truth = record["robots"][robot], w.robot(robot)
                pieces = sensor_on_target_pieces(record, cell, robot, sigma_plate, seed=2 * k)
                cov_t_g, _ = target_nests_covariance(r, cell)
                cov_g_s = np.array(record["covariance"]["robots"][robot]["H_g_s"])
                H_g_s_true = invert(w.H_k_g) @ truth.H_k_s
                H_g_s = np.array(r["H_g_s"])
                true_pieces = true_bench_pieces(w, truth.H_k_s)
                alone = {
                    piece: sensor_on_target(**dict(true_pieces, **{piece: np.array(r[piece])}))
                    for piece in BENCH_PIECES
                }
                poses = seen.per_posture(robot, cell.posed_postures(robot))
                for f in st.features.for_robot(robot):
                    posture = r["postures"][str(f.posture)]
                    H_w_g_true = poses[f.posture]
                    H_t_g, H_w_s = np.array(posture["H_t_g"]), np.array(posture["H_w_s"])
                    p_s = transform_points(invert(H_w_s), f.nominal)
                    p_g = transform_points(H_g_s, p_s)
                    p_t = transform_points(H_t_g, p_g)
                    H_t_g_true = invert(w.H_w_t) @ H_w_g_true
                    cases = {
                        "body_frame": (H_w_t, w.H_w_t, p_t, cov_w_t),
                        "target_nests": (H_t_g, H_t_g_true, p_g, cov_t_g),
                        "H_g_s": (H_g_s, H_g_s_true, p_s, cov_g_s),
                        "chain": (
                            H_w_s,
                            H_w_g_true @ H_g_s_true,
                            p_s,
                            np.array(
                                record["covariance"]["robots"][robot]["postures"][str(f.posture)]
                            ),
                        ),
                    }
                    for piece in BENCH_PIECES:
                        cases[piece] = (
                            alone[piece].H_g_s,
                            H_g_s_true,
                            p_s,
                            sensor_on_target_covariance(r, pieces, only=piece),
                        )
                    for term, (H, H_true, p, cov) in cases.items():
                        e = transform_points(H, p) - transform_points(H_true, p)
                        J = np.hstack([-skew(p), np.eye(3)])
                        sq[term].append(float(e @ e))
                        pred[term].append(float(np.trace(J @ cov @ J.T)))
        out: dict[str, float] = {"calibrations": float(calibrations)}
        for term in CHAIN_TERMS:
            true_rms, pred_rms = np.sqrt(np.mean(sq[term])), np.sqrt(np.mean(pred[term]))
            out[f"method1_{term}_error_rms_mm"] = float(true_rms)
            out[f"method1_{term}_predicted_rms_mm"] = float(pred_rms)
            out[f"method1_{term}_ratio"] = float(true_rms / pred_rms)
        return out


class _TargetPoses:
    """The world's true target pose at each of the tracker's shots while a robot carries it,
    grouped by the robot's stops (the bench's view of the truth; the station never reads it)."""

    def __init__(self, world: Any) -> None:
        self.stops: dict[str, list[list[np.ndarray]]] = {}
        robot_at, tracker_measure = world.robot_at, world.tracker_measure

        def at(name: str, q: np.ndarray) -> np.ndarray:
            self.stops.setdefault(name, []).append([])
            return robot_at(name, q)  # type: ignore[no-any-return]

        def measure() -> tuple[np.ndarray, np.ndarray]:
            where, name = world.target_at
            if where == "robot" and world.smr_at and world.smr_at[0] == "target_nest":
                self.stops[name][-1].append(world.H_w_g())
            return tracker_measure()  # type: ignore[no-any-return]

        world.robot_at, world.tracker_measure = at, measure

    def clear(self) -> None:
        self.stops.clear()

    def per_posture(self, robot: str, postures: list[int]) -> dict[int, np.ndarray]:
        """The first true target pose of each stop with shots, in the calibration's order of
        `postures` (one stop per posture)."""
        shot = [s[0] for s in self.stops.get(robot, []) if s]
        if len(shot) != len(postures):
            raise RuntimeError(
                f"{robot}: {len(shot)} stops with shots for {len(postures)} postures"
            )
        return dict(zip(postures, shot, strict=True))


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
            q = r.truth.joints_from_controller(np.radians(programs[name][f.posture]))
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
        "--check-chain",
        "--check-sensor-on-target",
        dest="check_chain",
        action="store_true",
        help="only: each term of method 1's covariance against the truth (no body)",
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
    elif args.check_chain:
        figures = asyncio.run(check_chain(args.world, args.calibrations))
    else:
        figures = asyncio.run(
            run(args.bodies, args.calibrations, methods, args.world, args.identify_harmonics)
        )
    report("bench_uncertainty (simulated station, real drivers)", figures, args.json)


if __name__ == "__main__":
    main()
