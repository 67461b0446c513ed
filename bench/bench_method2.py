"""Global calibration method 2 and 2c on the simulated cell, against the world's truth (issue 8).

The instruments are read by calling the simulated world directly (`World.tracker_measure`,
`World.probe`, `World.render` + `station.vision.measure_spheres`, `World.move_robot` for the
joints read): these calls stand in for the instrument drivers; the lead will move this bench onto
the daemon's path. Every estimate comes from `station.calibration` / `station.kinematics` fed with
those readings only; the truth (`world.robots[r].truth`, `World.H_w_s`, `World.H_w_f`) is read
only to score the results. Steps per robot:

1. H_w_t from the 6 body fiducials (tracker); 2. H_t_b by circle-point analysis (joint-1 sweep
and joint-2 sweep, 10 tracker shots each); 3. hand-eye by the target chain (target on its stand
in the sensor's view: 1 image; arm: 4 SMR nests + 4 surfaces of the rod's pin-hole key);
4. method 2 = nominal DH + 1-3; 5. method 2c: a D-optimal campaign of N tracker poses of an
SMR carried by the robot (default: in a nest of the target mounted on the rod; `--campaign-smr
flange` for the flange holder), `identify`, and the hand-eye against the identified flange from
K target-stand placements (each: 1 image + 4 tracker nest shots); 6. AX=XB: the target on its
stand, the robot moves the sensor around it (IK on the nominal model); sensor sphere centres =
true centres in S + N(0, 0.01 mm) (the stripes would miss the spheres at the larger view
angles); flange poses from the FK of the joints read; every OpenCV method, scored against the
true hand-eye (nominal FK). The method with the best self-consistency (chosen without the truth)
then serves as the hand-eye of a method-2 calibration (`axxb_method2_*`: nominal model,
circle-point base) and, with the identified model's FK and base, of a method-2c one
(`axxb_method2c_*`).

Feature error in W: for every programmed measuring posture of the robot, the feature's CAD
position is taken into S with the true sensor pose, mapped back to W with the calibration, and
compared (calibration error only, no vision noise). Instrument measurements: tracker shots, arm
probe runs (one per sphere / surface) and sensor images; the shared H_w_t is counted per robot.
Medians over repeated runs in one world (each repeat draws fresh instrument and robot noise
from the world's running streams; the truth stays). The 2c campaign is local by default: D-optimal
poses among candidates within ±30° per joint of the measuring postures (`--campaign-spread-deg 0`
for a global one); the 2c hand-eye uses target-stand placements at measuring postures (the
fixture is empty during calibration). When the image misses a sphere (or its centres do not fit
the target) the target is placed again, every image counted; `--ideal-sensor` replaces the vision
in the hand-eye steps by the true sphere centres + N(0, 0.01 mm).

Run: .venv/bin/python bench/bench_method2.py [--robot r1] [--repeats 3] [--ideal-sensor]
     [--campaign-poses 100] [--campaign-spread-deg 30] [--placements 3] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from common import machine, report

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sim_devices.world import World  # noqa: E402
from station.calibration.artefacts import key_frame, probed_sphere  # noqa: E402
from station.calibration.axxb import solve_axxb  # noqa: E402
from station.calibration.base_frame import base_frame_from_rows  # noqa: E402
from station.calibration.campaign import plan_campaign  # noqa: E402
from station.calibration.errors import CalibrationError  # noqa: E402
from station.calibration.handeye import (  # noqa: E402
    handeye_identified_flange,
    handeye_target_chain,
    match_spheres,
    target_in_sensor,
)
from station.calibration.method1 import target_in_arm  # noqa: E402
from station.calibration.method2 import Method2Calibration  # noqa: E402
from station.calibration.tracker_frames import body_frame, target_frame  # noqa: E402
from station.config import read_toml  # noqa: E402
from station.geometry import (  # noqa: E402
    from_axis_angle,
    invert,
    pose_difference,
    register_points,
    transform_points,
)
from station.kinematics import IKError, RobotModel, fk_batch, identify, ik  # noqa: E402
from station.vision.sphere import measure_spheres  # noqa: E402

WORLD = ROOT / "config" / "sim" / "world.toml"
PROGRAMS = ROOT / "config" / "sim" / "programs.toml"
SMR_GUESS_MM = (50.0, -20.0, 70.0)  # the SMR holder drawing, roughly
TARGET_ON_ROD_MM = np.array([0.0, 0.0, 162.0])  # target frame on the flange: rod + key drawing
SENSOR_SIGMA_MM = 0.01


class Counter:
    """Instrument reads of one calibration (and the noise of the ideal sensor)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.n = 0
        self.rng = rng

    def add(self, k: int = 1) -> None:
        self.n += k


def tracker(world: World, count: Counter) -> np.ndarray:
    count.add()
    return world.tracker_measure()[0]


def tracker_to_world(world: World, count: Counter) -> np.ndarray:
    """H_w_t from the fiducials; a set over the residual limit is shot again (3 tries: at 7 m
    the tracker's noise alone reaches the 0.08 mm limit now and then)."""
    fids = world.artefacts.fixture.fiducials()
    limit = world.artefacts.limits.fiducial_residual_mm
    failure = CalibrationError("body fiducials: not measured")
    for _ in range(3):
        meas = {}
        for i, name in enumerate(fids):
            world.place_smr("fiducial", str(i))
            meas[name] = tracker(world, count)
        try:
            return body_frame(fids, meas, limit).H
        except CalibrationError as exc:
            failure = exc
    raise failure


def base_sweeps(world: World, robot: str, model: RobotModel, count: Counter):
    world.place_smr("flange", robot)
    start = np.radians(world.robots[robot].config.calibration_joints_deg)
    rows_q, rows_p = [], []
    for joint, angles in ((0, np.linspace(-45, 45, 10)), (1, np.linspace(-20, 40, 10))):
        for a in angles:
            q = start.copy()
            q[joint] = np.radians(a)
            rows_q.append(world.move_robot(robot, q))
            rows_p.append(tracker(world, count))
    return base_frame_from_rows(model, np.array(rows_q), np.array(rows_p))


def sensor_sees_target(
    world: World, robot: str, count: Counter, ideal: bool = False
) -> np.ndarray | None:
    """H_s_g of the target on its stand: from the image (vision), or with `ideal` from the true
    sphere centres in S + N(0, 0.01 mm); None when the image misses a sphere or the centres do
    not fit the target (over the sensor registration limit)."""
    t = world.artefacts.target
    count.add()
    spheres_g = {f"S{i + 1}": np.array(c) for i, c in enumerate(t.spheres_g_mm)}
    limit = world.artefacts.limits.sensor_sphere_registration_rms_mm
    if ideal:
        H_s_g = invert(world.H_w_s(robot)) @ world.H_w_g()
        rng = world._rng("bench-ideal-sensor")
        seen = {
            n: transform_points(H_s_g, c) + rng.normal(0, SENSOR_SIGMA_MM, 3)
            for n, c in spheres_g.items()
        }
        return target_in_sensor(spheres_g, seen, limit).H
    sensor = world.robots[robot].sensor
    results = measure_spheres(world.render(robot), sensor, t.sphere_radius_mm, 3)
    centres = [r.centre_s_mm for r in results if r.ok]
    if len(centres) < 3:
        return None  # the stripes missed a sphere: the operator re-places the target
    try:
        named = match_spheres(centres, spheres_g, world.config.target.H_s_g_view.H)
        return target_in_sensor(spheres_g, named, limit).H
    except CalibrationError:
        return None


def handeye_chain(world: World, robot: str, count: Counter, ideal: bool) -> np.ndarray:
    """Target chain: target on the stand, sensor image, arm on the nests and the rod's key."""
    world.move_robot(robot, np.radians(world.robots[robot].config.calibration_joints_deg))
    H_s_g = None
    for _ in range(10):  # the operator re-places the target until the sensor sees all spheres
        world.put_target_on_stand(robot)
        H_s_g = sensor_sees_target(world, robot, count, ideal)
        if H_s_g is not None:
            break
    if H_s_g is None:
        raise CalibrationError("hand-eye: the sensor missed a target sphere in 10 placements")
    world.move_arm(robot)
    t = world.artefacts.target
    nests = {}
    for j, name in enumerate(t.nests()):
        P, r_probe = world.probe(("target_smr", j), 12)
        count.add()
        nests[name] = probed_sphere(P, r_probe, t.smr_radius_mm, name).centre_mm
    H_a_g = target_in_arm(t.nests(), nests, world.artefacts.limits.nest_residual_mm).H
    surfaces = {}
    for s, n in (("face", 20), ("pin", 12), ("keyway_left", 10), ("keyway_right", 10)):
        surfaces[s], r_probe = world.probe(("key", "rod", s), n)
        count.add()
    H_a_f = key_frame(
        surfaces["face"],
        surfaces["pin"],
        surfaces["keyway_left"],
        surfaces["keyway_right"],
        r_probe,
        "rod pin-hole key",
        world.artefacts.limits.key_max_x_uncertainty_deg,
    ).H_a_k
    return handeye_target_chain(H_a_f, H_a_g, H_s_g)


def feature_errors(world: World, robot: str, cal: Method2Calibration) -> np.ndarray:
    """3D error (mm) in W of each programmed posture's feature (CAD point, true sensor pose)."""
    feats = {f.name: f for f in world.features.features}
    errors = []
    for row in read_toml(PROGRAMS)["postures"]:
        if row["robot"] != robot:
            continue
        q = world.move_robot(robot, np.radians(row["joints_deg"]))
        p_w = feats[row["feature"]].nominal
        p_s = transform_points(invert(world.H_w_s(robot)), p_w)
        errors.append(float(np.linalg.norm(cal.measure(q, p_s) - p_w)))
    return np.array(errors)


def program(robot: str) -> np.ndarray:
    """The robot's measuring postures (controller joints, rad) from its taught program."""
    rows = [r for r in read_toml(PROGRAMS)["postures"] if r["robot"] == robot]
    return np.radians([r["joints_deg"] for r in rows])


def campaign_identify(world, robot, model, n, spread_deg, seed, count, smr: str):
    """Plan (local around the program when spread_deg > 0), shoot the SMR, identify.

    smr "flange": the SMR holder on the flange (≈ 95 mm out); "nest": the SMR in nest N4 of the
    target mounted on the rod (≈ 200 mm out, nearer the sensor's working point, so the
    identified model extrapolates less to the features); the sensor is mounted back afterwards.
    """
    if smr == "nest":
        guess = tuple(TARGET_ON_ROD_MM + np.array(world.artefacts.target.nests_g_mm[3]))
    else:
        guess = SMR_GUESS_MM
    local = {}
    if spread_deg > 0:
        local = {
            "around_q_rad": model.joints_from_controller(program(robot)),
            "spread_rad": np.radians(spread_deg),
        }
    plan = plan_campaign(model, n, guess, seed=seed, **local)
    if smr == "nest":
        world.mount(robot, "target")
        world.place_smr("target_nest", "3")
    else:
        world.place_smr("flange", robot)
    Q, P = [], []
    for q in plan.q_ctrl_rad:
        Q.append(world.move_robot(robot, q))
        P.append(tracker(world, count))
    world.mount(robot, "sensor")
    Q_model = model.joints_from_controller(np.array(Q))
    return plan, identify(model, Q_model, np.array(P), smr_guess_mm=guess)


def handeye_on_identified_flange(world, robot, ident, placements_q_ctrl, count, ideal):
    """H_f'_s from target-stand placements at the given postures (controller joints, rad):
    at each, sensor image + 4 tracker nest shots + identified FK of the joints read."""
    t = world.artefacts.target
    H_b_f, H_t_s = [], []
    for q_cmd in placements_q_ctrl:
        q = world.move_robot(robot, q_cmd)
        H_s_g = None
        for _ in range(3):  # re-place the target until the sensor sees all three spheres
            world.put_target_on_stand(robot)
            H_s_g = sensor_sees_target(world, robot, count, ideal)
            if H_s_g is not None:
                break
        if H_s_g is None:
            continue
        meas = {}
        for j, name in enumerate(t.nests()):
            world.place_smr("target_nest", str(j))
            meas[name] = tracker(world, count)
        H_t_g = target_frame(t.nests(), meas, world.artefacts.limits.nest_residual_mm).H
        H_t_s.append(H_t_g @ invert(H_s_g))
        H_b_f.append(fk_batch(ident.model, ident.model.joints_from_controller(q)[None])[0])
    if not H_b_f:
        raise CalibrationError("2c hand-eye: the sensor missed a sphere at every placement")
    p_cross_s, _ = world.robots[robot].sensor.laser_axis  # the working point, in S
    return handeye_identified_flange(ident.H_t_b, H_b_f, H_t_s, about_x_mm=p_cross_s)[0]


def ideal_H_s_g(world: World, robot: str, rng: np.random.Generator) -> np.ndarray:
    """H_s_g from the true sphere centres in S + N(0, 0.01 mm) (the AX=XB views)."""
    spheres_g = np.array(world.artefacts.target.spheres_g_mm)
    H_s_g_true = invert(world.H_w_s(robot)) @ world.H_w_g()
    c_s = transform_points(H_s_g_true, spheres_g) + rng.normal(0, SENSOR_SIGMA_MM, (3, 3))
    return register_points(spheres_g, c_s).H_a_b


def axxb_poses(world, robot, model, cal: Method2Calibration, n: int, rng):
    """Joints read (ctrl, rad) and H_s_g at n views of the target on its stand: the robot tilts
    the sensor 10-35° about the target and rolls it ±60°, planned with IK on the method-2
    calibration (nominal model) around the target pose it measures first."""
    q0 = world.move_robot(robot, np.radians(world.robots[robot].config.calibration_joints_deg))
    world.put_target_on_stand(robot)
    H_w_g = cal.H_w_s(q0) @ ideal_H_s_g(world, robot, rng)
    H_g_s0 = invert(world.config.target.H_s_g_view.H)
    Q, H_s_g = [], []
    seed = model.joints_from_controller(q0)
    while len(Q) < n:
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
    return np.array(Q), H_s_g


def axxb_figures(world, robot, model, H_w_b, Q, H_s_g, prefix: str) -> dict[str, float]:
    """Every OpenCV method on the views with `model`'s FK; the method with the best
    self-consistency (no truth) is used as the hand-eye of a method-2 calibration."""
    H_b_f = fk_batch(model, model.joints_from_controller(Q))
    solutions, selection = solve_axxb(list(H_b_f), H_s_g)
    out: dict[str, float] = {}
    H_f_s_true = invert(world.H_w_f(robot)) @ world.H_w_s(robot)
    for s in solutions:
        if prefix == "axxb":
            e = pose_difference(s.H_f_s, H_f_s_true) if s.ok else (float("nan"), float("nan"))
            out[f"axxb_{s.method}_error_mm"], out[f"axxb_{s.method}_error_deg"] = e
    best = min((s for s in solutions if s.ok), key=lambda s: s.consistency_max_mm)
    kind, method = ("nominal", "method2") if prefix == "axxb" else ("identified", "method2c")
    cal = Method2Calibration(robot, H_w_b, best.H_f_s, model, kind)
    out[f"axxb_{method}_feature_error_max_mm"] = float(feature_errors(world, robot, cal).max())
    out[f"{prefix}_motions_rejected"] = selection.rejected_small + selection.rejected_near_180
    out[f"{prefix}_poses_kept"] = len(selection.kept)
    return out


def run(world: World, robot: str, args: argparse.Namespace, seed: int) -> dict[str, float]:
    """One full calibration of `robot` by methods 2 and 2c and the AX=XB comparison."""
    model = world.robots[robot].truth.nominal  # the nominal table the station loads
    truth = world.robots[robot].truth
    out: dict[str, float] = {}
    rng = np.random.default_rng(seed)
    c2 = Counter(rng)
    H_w_t = tracker_to_world(world, c2)
    c2c = Counter(rng)
    c2c.add(c2.n)
    bf = base_sweeps(world, robot, model, c2)
    H_w_b = H_w_t @ bf.H_t_b
    cos_z = float(np.clip(truth.H_w_b[:3, 2] @ H_w_b[:3, 2], -1.0, 1.0))
    out["base_axis_error_deg"] = float(np.degrees(np.arccos(cos_z)))
    out["base_frame_error_mm"], out["base_frame_error_deg"] = pose_difference(H_w_b, truth.H_w_b)
    out["base_common_normal_minus_a1_mm"] = bf.common_normal_mm - abs(bf.a1_model_mm)
    out["base_axis_skew_deg"] = bf.axis_skew_deg
    out["base_circle_rms_max_mm"] = max(bf.axis1.rms_mm, bf.axis2.rms_mm)

    H_f_s = handeye_chain(world, robot, c2, args.ideal_sensor)
    H_f_s_true = invert(world.H_w_f(robot)) @ world.H_w_s(robot)
    e_mm, e_deg = pose_difference(H_f_s, H_f_s_true)
    out["handeye_target_chain_error_mm"], out["handeye_target_chain_error_deg"] = e_mm, e_deg
    cal2 = Method2Calibration(robot, H_w_b, H_f_s, model, "nominal")
    err2 = feature_errors(world, robot, cal2)
    out["method2_feature_error_max_mm"] = float(err2.max())
    out["method2_feature_error_rms_mm"] = float(np.sqrt(np.mean(err2**2)))
    out["method2_instrument_measurements"] = c2.n

    plan, ident = campaign_identify(
        world,
        robot,
        model,
        args.campaign_poses,
        args.campaign_spread_deg,
        seed,
        c2c,
        args.campaign_smr,
    )
    out["campaign_condition_number"] = plan.condition_number
    out["identification_condition_number"] = ident.report.condition_number
    out["identification_residual_rms_mm"] = ident.report.residual_rms_mm
    Qp = program(robot)
    idx = np.linspace(0, len(Qp) - 1, args.placements).round().astype(int)
    H_fid_s = handeye_on_identified_flange(world, robot, ident, Qp[idx], c2c, args.ideal_sensor)
    cal2c = Method2Calibration(robot, H_w_t @ ident.H_t_b, H_fid_s, ident.model, "identified")
    err2c = feature_errors(world, robot, cal2c)
    out["method2c_feature_error_max_mm"] = float(err2c.max())
    out["method2c_feature_error_rms_mm"] = float(np.sqrt(np.mean(err2c**2)))
    out["method2c_instrument_measurements"] = c2c.n
    out["feature_postures"] = len(err2)
    # method 1 with the same counting: fiducials, sphere plate (1 image + 3 arm spheres), the
    # sensor's and the target's keys (4 + 4 surfaces), the target's nests by the arm (4), then
    # 4 tracker nest shots per posture
    out["method1_instrument_measurements"] = 6 + 4 + 8 + 4 + 4 * len(err2)

    Q, H_s_g = axxb_poses(world, robot, model, cal2, args.axxb_poses, rng)
    out |= axxb_figures(world, robot, model, H_w_b, Q, H_s_g, "axxb")
    out |= axxb_figures(world, robot, ident.model, H_w_t @ ident.H_t_b, Q, H_s_g, "axxb_identified")
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", type=Path, metavar="PATH", help="write the figures as JSON")
    p.add_argument("--robot", default="r1")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--campaign-poses", type=int, default=100)
    p.add_argument(
        "--campaign-spread-deg",
        type=float,
        default=30.0,
        help="local campaign: ± per joint around the measuring postures (0: global)",
    )
    p.add_argument("--placements", type=int, default=3, help="target-stand placements (2c)")
    p.add_argument(
        "--campaign-smr",
        choices=("nest", "flange"),
        default="nest",
        help="2c campaign SMR: in a nest of the target on the rod, or the flange holder",
    )
    p.add_argument("--axxb-poses", type=int, default=12)
    p.add_argument(
        "--ideal-sensor",
        action="store_true",
        help="hand-eye steps: true sphere centres + 0.01 mm noise instead of the vision",
    )
    args = p.parse_args()
    world = World.from_file(WORLD)  # one world: each repeat draws fresh noise from its streams
    runs = [run(world, args.robot, args, seed=k) for k in range(args.repeats)]
    figures = {}
    for key in runs[0]:
        finite = [r[key] for r in runs if np.isfinite(r[key])]
        figures[key] = statistics.median(finite) if finite else float("nan")
        if len(finite) < len(runs) and key.endswith("_error_mm"):
            figures[key[: -len("_error_mm")] + "_failed_runs"] = len(runs) - len(finite)
    methods = [k[5:-9] for k in figures if k.startswith("axxb_") and k.endswith("_error_mm")]
    solved = [m for m in methods if np.isfinite(figures[f"axxb_{m}_error_mm"])]
    best = min(solved, key=lambda m: figures[f"axxb_{m}_error_mm"])
    figures["handeye_cv2_best_error_mm"] = figures[f"axxb_{best}_error_mm"]
    figures["method2c_feature_error_max_worst_run_mm"] = max(
        r["method2c_feature_error_max_mm"] for r in runs
    )
    title = f"method 2 / 2c on the simulated cell, robot {args.robot}, median of {args.repeats}"
    report(title, figures, None)
    print(f"handeye_cv2_best_method  {best}")
    if args.json is not None:
        payload = {
            "figures": figures,
            "handeye_cv2_best_method": best,
            "robot": args.robot,
            "repeats": args.repeats,
            "options": {k: v for k, v in vars(args).items() if k != "json"},
            "machine": machine(),
            "date": time.strftime("%Y-%m-%d"),
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(payload, indent=2) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
