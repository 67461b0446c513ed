"""Global calibration methods 2 and 2c on the simulated station, through the real drivers (issue 8).

Everything runs on `BenchStation` (bench/harness.py: sim devices on their real transports, the
drivers the daemon builds, the guided procedures of `station.calibration.method2_procedure`
with a sim operator, the calibration store and the daemon's pose source): the robot moves by
posture number (the calibration postures of config/calibration_postures.toml), the joints are
read over CAN, the tracker and the arm over their serial protocols, the sensor images over the
camera protocol. The truth (`world.robots[r].truth`, `World.H_w_s`, `World.H_w_f`) is read only
to score. Per repeat and robot:

1. method 2 ("kinematic"): body fiducials, base frame from the joint-1 / joint-2 sweeps
   (10 tracker shots each), hand-eye by the target chain (target on its stand: 1 image; arm:
   4 SMR nests + 4 surfaces of the rod's pin-hole key), nominal DH table;
2. method 2c ("kinematic_compensated"): fiducials, the campaign (target on the rod, SMR in its
   nest N4, first `--campaign-poses` of the 100 taught campaign postures: they were chosen
   greedily D-optimal, so any prefix is the greedy choice of that size), identification, the
   hand-eye against the identified flange from `--placements` target-stand placements at
   measuring postures (1 image + 4 tracker nest shots each);
3. one body measured by the daemon's cycle with the 2c calibration (vision included);
4. AX=XB truth-fed (keys `axxb_*`, not through the drivers: the robot programs hold no such
   views of the target): the target on its stand, the robot moved in the world to 12 views
   planned by IK on the method-2 calibration (sensor tilted 10-35° about the target, rolled
   ±60°), sensor sphere centres = true centres in S + N(0, 0.01 mm), flange poses from the FK of
   the joints read; every OpenCV method scored against the true hand-eye; the most
   self-consistent one (no truth) then serves as the hand-eye of a method-2 (nominal model) and
   a method-2c (identified model) calibration;
5. AX=XB through the drivers (keys `axxb_board_*`): the robot moved by posture number to the
   first `--board-views` taught sensor views over the calibration board on its bench (the views
   of method sensor, which the harness ran first), joints read over CAN, a ring-light frame
   through the camera driver, the ChArUco corners detected (station/sensorcal/detect.py) and the
   board pose H_s_board by PnP with the sensor's active calibration
   (station/calibration/axxb_board.py); flange poses from the FK of the joints read with the
   nominal model (method 2's) and with the identified one (2c's); every OpenCV method and our
   own reprojection refinement (from the most self-consistent OpenCV solution) scored as in 4;
   and, for scoring only, the same board poses with the true flange poses
   (`axxb_board_true_flange_*`: the error of the detected board poses alone). In the first
   `--board-repeats` repeats only (default 1: the board frames take the renderer seconds each).

Feature error in W: at every programmed measuring posture of the robot (moved there through the
driver, joints read over CAN), the feature's CAD point taken into S with the true sensor pose,
mapped back to W by the daemon's pose source from the stored record, against the CAD point
(calibration error only); `holdout_cut_method2_over_2c` is the RMS of method 2 over that of 2c
there (the identification judged on poses it was not fitted to). Instrument measurements:
tracker shots + arm probe runs + sensor images (the fiducials counted in each method). Medians
over repeats in one station (each repeat draws fresh instrument and robot noise; the truth
stays).

Run: .venv/bin/python -m bench.bench_method2 [--robot r1] [--repeats 3] [--campaign-poses 100]
     [--placements 3] [--axxb-poses 12] [--board-views 15] [--board-repeats 1]
     [--world config/sim/world.toml] [--identify-harmonics S,L,U] [--json PATH]
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import logging
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.common import machine, report
from bench.harness import ROOT, BenchStation, feature_errors
from drivers.can_joints.interface import settled_joints
from station.calibration.axxb import HAND_EYE_METHODS, ROBOT_WORLD_METHODS, solve_axxb
from station.calibration.axxb_board import board_pose, refine_handeye
from station.calibration.method2 import Method2Calibration
from station.calibration.methods import PoseSource, pose_source
from station.calibration.sensor_procedure import CAPTURE_TIMEOUT_S, RING, RING_EXPOSURE_US
from station.config.calibration_postures import PostureRange
from station.geometry import (
    from_axis_angle,
    invert,
    pose_difference,
    register_points,
    transform_points,
)
from station.kinematics import IKError, fk_batch, ik
from station.sensorcal.detect import BoardView, detect_board
from station.vision.sensor import SensorModel

SENSOR_SIGMA_MM = 0.01


async def calibrate(st: BenchStation, method: str, robot: str, args) -> dict[str, Any]:
    """One calibration through the drivers, stored active; the record."""
    cp = st.station.calibration_postures
    assert cp is not None, "the station config names no calibration_postures_file"
    cp = cp.model_copy(
        update={
            "campaign": PostureRange(first=cp.campaign.first, count=args.campaign_poses),
            "handeye_placements": args.placements,
        }
    )
    cell = dataclasses.replace(st.station.cell, calibration_postures=cp)
    if method == "kinematic_compensated" and args.identify_harmonics:
        model = cell.models[robot]
        joints = args.identify_harmonics.split(",")
        fit = model.replace(identify_harmonics=tuple(j in joints for j in model.joint_names))
        cell = dataclasses.replace(cell, models={**cell.models, robot: fit})
    record, _seconds = await st.calibrate(method, [robot], cell)
    return record


def measurements(record: dict[str, Any]) -> tuple[int, int]:
    """(tracker shots + arm probe runs + images, arm points) of a record."""
    w = record["workload"]
    runs = sum(1 for e in record["events"] if e["kind"] == "arm")
    return w["tracker"] + runs + w["images"], w["arm_points"]


async def posture_feature_errors(st: BenchStation, robot: str, poses: PoseSource) -> np.ndarray:
    """3D error (mm) in W of each measuring posture's feature (CAD point, true sensor pose)."""
    world, drivers = st.cell.world, st.drivers.robots[robot]
    errors = []
    for f in st.features.for_robot(robot):
        await drivers.motion.move_to(f.posture, 60.0)
        q = (await settled_joints(drivers.joints, time.time(), 5.0)).q_rad
        p_s = transform_points(invert(world.H_w_s(robot)), f.nominal)
        errors.append(float(np.linalg.norm(transform_points(poses(f.posture, q), p_s) - f.nominal)))
    return np.array(errors)


def ideal_H_s_g(world, robot: str, rng: np.random.Generator) -> np.ndarray:
    """H_s_g from the true sphere centres in S + N(0, 0.01 mm) (the AX=XB views)."""
    spheres_g = np.array(world.artefacts.target.spheres_g_mm)
    H_s_g_true = invert(world.H_w_s(robot)) @ world.H_w_g()
    c_s = transform_points(H_s_g_true, spheres_g) + rng.normal(0, SENSOR_SIGMA_MM, (3, 3))
    return register_points(spheres_g, c_s).H_a_b


def axxb_views(world, robot, model, cal: Method2Calibration, q0, H_s_g_view, n: int, rng):
    """Joints read (ctrl, rad) and H_s_g at n views of the target on its stand, the robot moved
    in the world (not through the controller) around the target pose measured at q0."""
    world.move_robot(robot, q0)
    world.put_target_on_stand(robot)
    H_w_g = cal.H_w_s(q0) @ ideal_H_s_g(world, robot, rng)
    H_g_s0 = invert(H_s_g_view)
    Q, H_s_g = [], []
    seed = model.joints_from_controller(q0)
    for _ in range(50 * n):
        if len(Q) == n:
            break
        axis = rng.normal(size=3)
        tilt = from_axis_angle(axis / np.linalg.norm(axis) * np.radians(rng.uniform(10, 35)))
        roll = from_axis_angle([0, 0, np.radians(rng.uniform(-60, 60))])
        H_b_f_goal = invert(cal.H_w_b) @ H_w_g @ tilt @ H_g_s0 @ roll @ invert(cal.H_f_s)
        try:
            sol = ik(model, H_b_f_goal, seed, restarts=4)
        except IKError:
            continue
        Q.append(world.move_robot(robot, model.joints_to_controller(sol.q_rad)))
        H_s_g.append(ideal_H_s_g(world, robot, rng))
    if len(Q) < n:
        raise RuntimeError(f"AX=XB views: IK reached {len(Q)} of {n} views in {50 * n} draws")
    return np.array(Q), H_s_g


async def board_views(
    st: BenchStation, robot: str, n: int
) -> tuple[np.ndarray, list[BoardView], SensorModel, int | None, list[tuple[np.ndarray, ...]]]:
    """Through the drivers: at the first `n` taught sensor views (over the bench board) the
    joints read over CAN and the board detected in the ring-light frame of the camera driver;
    the sensor model it is measured with (its active sensor calibration, and its id; else the
    nominal file, None); for scoring only, the true (H_s_board, H_w_f) of each view."""
    cp, board = st.station.calibration_postures, st.station.cell.board
    if cp is None or cp.sensor_views is None:
        raise RuntimeError("calibration_postures.sensor_views: no sensor views taught")
    assert board is not None, "the station config names no boards_file"
    sensor, sensor_id = st.station.active_sensor(robot)
    d, world = st.drivers.robots[robot], st.cell.world
    H_w_board = world.H_w_board(robot)
    if H_w_board is None:
        raise RuntimeError(f"the world has no calibration board beside {robot}")
    Q, views, truth = [], [], []
    for k, posture in enumerate(cp.sensor_views.numbers()[:n]):
        await d.motion.move_to(posture, 60.0)
        Q.append((await settled_joints(d.joints, time.time(), 5.0)).q_rad)
        frame = await d.camera.capture(CAPTURE_TIMEOUT_S, exposure_us=RING_EXPOSURE_US, lights=RING)
        views.append(detect_board(frame.image, board, f"v{k:02d}"))
        truth.append((invert(world.H_w_s(robot)) @ H_w_board, world.H_w_f(robot)))
    return np.array(Q), views, sensor, sensor_id, truth


def true_flange_figures(H_w_f, H_s_board, H_f_s_true, board) -> dict[str, float]:
    """The board views' AX=XB with the true flange poses (scoring only: the error of the
    detected board poses alone, without the robot model's)."""
    solutions, _ = solve_axxb(H_w_f, H_s_board)
    out: dict[str, float] = {}
    for s in solutions:
        e = pose_difference(s.H_f_s, H_f_s_true) if s.ok else (float("nan"), float("nan"))
        key = f"axxb_board_true_flange_{s.method}_error"
        out[f"{key}_mm"], out[f"{key}_deg"] = e
    best = min((s for s in solutions if s.ok), key=lambda s: s.consistency_max_mm)
    views, sensor = board
    own = refine_handeye(H_w_f, views, sensor.camera_matrix, sensor.dist_coeffs, best.H_f_s)
    key = "axxb_board_true_flange_own"
    out[f"{key}_error_mm"], out[f"{key}_error_deg"] = pose_difference(own.H_f_s, H_f_s_true)
    out[f"{key}_reprojection_rms_px"] = own.rms_px
    return out


async def axxb_figures(
    st, robot, cal: Method2Calibration, Q, H_s_x, H_f_s_true, prefix: str, board=None
) -> dict[str, float]:
    """Every OpenCV method on the views (H_s_x: target or board in S) with `cal`'s model FK;
    the most self-consistent one (no truth) as the hand-eye of `cal`, scored at the measuring
    postures. A prefix ending in "_identified" is the identified model (its flange F' is not
    the physical one: no hand-eye error against the truth). `board` = (views, sensor): our own
    reprojection refinement too, from that OpenCV solution."""
    model = cal.model
    H_b_f = fk_batch(model, model.joints_from_controller(Q))
    solutions, selection = solve_axxb(list(H_b_f), H_s_x)
    identified = prefix.endswith("_identified")
    base = prefix.removesuffix("_identified")
    method = "method2c" if identified else "method2"
    out: dict[str, float] = {}
    for s in solutions:
        if not identified:
            e = pose_difference(s.H_f_s, H_f_s_true) if s.ok else (float("nan"), float("nan"))
            out[f"{base}_{s.method}_error_mm"], out[f"{base}_{s.method}_error_deg"] = e
    best = min((s for s in solutions if s.ok), key=lambda s: s.consistency_max_mm)
    trial = dataclasses.replace(cal, H_f_s=best.H_f_s)
    errs = await posture_feature_errors(st, robot, lambda _p, q: trial.H_w_s(q))
    out[f"{base}_{method}_feature_error_max_mm"] = float(errs.max())
    out[f"{prefix}_motions_rejected"] = selection.rejected_small + selection.rejected_near_180
    out[f"{prefix}_poses_kept"] = len(selection.kept)
    if board is not None:
        views, sensor = board
        own = refine_handeye(H_b_f, views, sensor.camera_matrix, sensor.dist_coeffs, best.H_f_s)
        if not identified:
            out[f"{base}_own_error_mm"], out[f"{base}_own_error_deg"] = pose_difference(
                own.H_f_s, H_f_s_true
            )
        out[f"{prefix}_own_reprojection_rms_px"] = own.rms_px
        out[f"{prefix}_own_view_rms_max_px"] = own.view_rms_max_px
        trial = dataclasses.replace(cal, H_f_s=own.H_f_s)
        errs = await posture_feature_errors(st, robot, lambda _p, q: trial.H_w_s(q))
        out[f"{base}_own_{method}_feature_error_max_mm"] = float(errs.max())
    return out


async def run(st: BenchStation, robot: str, args, k: int) -> dict[str, float]:
    """One calibration of `robot` by methods 2 and 2c, a body cycle, the AX=XB comparison."""
    world = st.cell.world
    truth = world.robots[robot].truth
    out: dict[str, float] = {}

    rec2 = await calibrate(st, "kinematic", robot, args)
    r2 = rec2["robots"][robot]
    cal2 = Method2Calibration.from_dict(r2["calibration"])
    bf = r2["calibration"]["info"]["base_frame"]
    cos_z = float(np.clip(truth.H_w_b[:3, 2] @ cal2.H_w_b[:3, 2], -1.0, 1.0))
    out["base_axis_error_deg"] = float(np.degrees(np.arccos(cos_z)))
    out["base_frame_error_mm"], out["base_frame_error_deg"] = pose_difference(
        cal2.H_w_b, truth.H_w_b
    )
    out["base_common_normal_minus_a1_mm"] = bf["common_normal_minus_a1_mm"]
    out["base_axis_skew_deg"] = bf["axis_skew_deg"]
    out["base_circle_rms_max_mm"] = max(s["circle_rms_mm"] for s in bf["sweeps"])
    H_f_s_true = invert(world.H_w_f(robot)) @ world.H_w_s(robot)  # the sensor is mounted
    e_mm, e_deg = pose_difference(cal2.H_f_s, H_f_s_true)
    out["handeye_target_chain_error_mm"], out["handeye_target_chain_error_deg"] = e_mm, e_deg
    err2 = await posture_feature_errors(st, robot, pose_source(robot, rec2))
    out["method2_feature_error_max_mm"] = float(err2.max())
    out["method2_feature_error_rms_mm"] = float(np.sqrt(np.mean(err2**2)))
    out["method2_instrument_measurements"], out["method2_arm_points"] = measurements(rec2)

    rec2c = await calibrate(st, "kinematic_compensated", robot, args)
    cal2c = Method2Calibration.from_dict(rec2c["robots"][robot]["calibration"])
    info = rec2c["robots"][robot]["calibration"]["info"]
    out["campaign_condition_number"] = info["campaign_condition_number"]
    out["identification_condition_number"] = info["identification"]["condition_number"]
    out["identification_residual_rms_mm"] = info["identification"]["residual_rms_mm"]
    out["handeye_identified_spread_max_mm"] = info["handeye_spread_max_mm"]
    err2c = await posture_feature_errors(st, robot, pose_source(robot, rec2c))
    out["method2c_feature_error_max_mm"] = float(err2c.max())
    out["method2c_feature_error_rms_mm"] = float(np.sqrt(np.mean(err2c**2)))
    out["method2c_instrument_measurements"], _ = measurements(rec2c)
    # The identification judged on poses it was not fitted to: the measuring postures are not
    # campaign postures, so nominal (method 2) against identified (2c) RMS there is the holdout cut.
    out["holdout_cut_method2_over_2c"] = out["method2_feature_error_rms_mm"] / max(
        out["method2c_feature_error_rms_mm"], 1e-12
    )
    out["feature_postures"] = len(err2)
    # method 1 with the same counting: fiducials, sphere plate (1 image + 3 arm spheres), the
    # sensor's and the target's keys (4 + 4 surfaces), the target's nests by the arm (4), then
    # 4 tracker nest shots per posture
    out["method1_instrument_measurements"] = 6 + 4 + 8 + 4 + 4 * len(err2)

    result, body = await st.measure(k + 1, [robot])  # the daemon's cycle, 2c active
    measured = list(feature_errors(result, body).values())
    out["method2c_measured_features"] = len(measured)
    out["method2c_measured_feature_error_max_mm"] = float(np.max(measured))
    out["method2c_measured_feature_error_median_mm"] = float(np.median(measured))

    rng = np.random.default_rng(k)
    cp = st.station.calibration_postures
    assert cp is not None
    await st.drivers.robots[robot].motion.move_to(cp.calibration_posture, 60.0)
    q0 = (await settled_joints(st.drivers.robots[robot].joints, time.time(), 5.0)).q_rad
    Q, H_s_g = axxb_views(
        world, robot, cal2.model, cal2, q0, cp.target_view_s_g.H, args.axxb_poses, rng
    )
    world.robot_at(robot, q0)  # back where the controller left it
    world.put_target_on_bench()
    out |= await axxb_figures(st, robot, cal2, Q, H_s_g, H_f_s_true, "axxb")
    out |= await axxb_figures(st, robot, cal2c, Q, H_s_g, H_f_s_true, "axxb_identified")

    if k < args.board_repeats:
        out |= await board_figures(st, robot, args.board_views, cal2, cal2c, H_f_s_true)
    return out


async def board_figures(
    st: BenchStation, robot: str, n: int, cal2, cal2c, H_f_s_true
) -> dict[str, float]:
    """AX=XB through the drivers: the first `n` taught board views, board poses by PnP with the
    sensor's calibrated model, flange poses from the joints read (nominal model: `axxb_board_*`;
    identified model: `axxb_board_identified_*`; the truth's: `axxb_board_true_flange_*`)."""
    t0 = time.perf_counter()
    Qb, views, sensor, sensor_id, true_views = await board_views(st, robot, n)
    out = {"axxb_board_capture_wall_s": time.perf_counter() - t0}
    out["axxb_board_views"] = len(views)
    out["axxb_board_sensor_calibrated"] = float(sensor_id is not None)
    H_s_board = [board_pose(v, sensor.camera_matrix, sensor.dist_coeffs) for v in views]
    d = [pose_difference(H, T[0]) for H, T in zip(H_s_board, true_views, strict=True)]
    out["axxb_board_pose_error_max_mm"] = max(e[0] for e in d)
    out["axxb_board_pose_error_max_deg"] = max(e[1] for e in d)
    board = (views, sensor)
    out |= true_flange_figures([T[1] for T in true_views], H_s_board, H_f_s_true, board)
    out |= await axxb_figures(st, robot, cal2, Qb, H_s_board, H_f_s_true, "axxb_board", board)
    out |= await axxb_figures(
        st, robot, cal2c, Qb, H_s_board, H_f_s_true, "axxb_board_identified", board
    )
    return out


async def bench(args: argparse.Namespace) -> list[dict[str, float]]:
    async with BenchStation(time_scale=0.001, bodies=args.repeats, world=args.world) as st:
        return [await run(st, args.robot, args, k) for k in range(args.repeats)]


def best_method(figures: dict[str, float], base: str) -> str:
    """The OpenCV method with the lowest median hand-eye error of `base` (scored on the truth)."""
    solved = [
        m
        for m in list(HAND_EYE_METHODS) + list(ROBOT_WORLD_METHODS)
        if np.isfinite(figures.get(f"{base}_{m}_error_mm", float("nan")))
    ]
    return min(solved, key=lambda m: figures[f"{base}_{m}_error_mm"])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", type=Path, metavar="PATH", help="write the figures as JSON")
    p.add_argument("--robot", default="r1")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument(
        "--campaign-poses", type=int, default=100, help="first N of the taught campaign (≤ 100)"
    )
    p.add_argument("--placements", type=int, default=3, help="target-stand placements (2c)")
    p.add_argument("--axxb-poses", type=int, default=12, help="truth-fed AX=XB views")
    p.add_argument(
        "--board-views", type=int, default=15, help="AX=XB board views (first N taught, ≤ 15)"
    )
    p.add_argument(
        "--board-repeats",
        type=int,
        default=1,
        help="repeats with the board-view AX=XB (the first N; about a minute each)",
    )
    p.add_argument(
        "--world", type=Path, default=ROOT / "config/sim/world.toml", help="world file (truth)"
    )
    p.add_argument(
        "--identify-harmonics",
        default="",
        metavar="JOINTS",
        help="2c also identifies the angle harmonics of these joints, e.g. S,L,U,R,B,T (the "
        "model class of station.kinematics.identification; default: as the model file marks)",
    )
    args = p.parse_args()
    logging.basicConfig(level=logging.WARNING)
    logging.getLogger("can.interfaces.socketcand").setLevel(logging.ERROR)
    t0 = time.perf_counter()
    runs = asyncio.run(bench(args))
    figures = {}
    for key in dict.fromkeys(k for r in runs for k in r):  # board keys: first runs only
        have = [r[key] for r in runs if key in r]
        finite = [v for v in have if np.isfinite(v)]
        figures[key] = statistics.median(finite) if finite else float("nan")
        if len(finite) < len(have) and key.endswith("_error_mm"):
            figures[key[: -len("_error_mm")] + "_failed_runs"] = len(have) - len(finite)
    figures["axxb_board_runs"] = min(args.board_repeats, args.repeats)
    best = best_method(figures, "axxb")
    figures["handeye_cv2_best_error_mm"] = figures[f"axxb_{best}_error_mm"]
    best_board = None  # --board-repeats 0: no board views, no board figures
    if args.board_repeats > 0:
        best_board = best_method(figures, "axxb_board")
        figures["handeye_cv2_board_best_error_mm"] = figures[f"axxb_board_{best_board}_error_mm"]
    figures["method2c_feature_error_max_worst_run_mm"] = max(
        r["method2c_feature_error_max_mm"] for r in runs
    )
    figures["wall_s_per_repeat"] = (time.perf_counter() - t0) / args.repeats
    title = (
        f"method 2 / 2c on the simulated station (real drivers), robot {args.robot}, "
        f"median of {args.repeats}"
    )
    report(title, figures, None)
    print(f"handeye_cv2_best_method  {best}")
    print(f"handeye_cv2_board_best_method  {best_board}")
    if args.json is not None:
        payload = {
            "figures": figures,
            "handeye_cv2_best_method": best,
            "handeye_cv2_board_best_method": best_board,
            "robot": args.robot,
            "repeats": args.repeats,
            "options": {
                k: str(v) if isinstance(v, Path) else v
                for k, v in vars(args).items()
                if k != "json"
            },
            "machine": machine(),
            "date": time.strftime("%Y-%m-%d"),
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(payload, indent=2) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
