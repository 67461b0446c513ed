"""Cycle time of the 69-feature program on the simulated station with the real robot class's
motion and image times, beside the market's anchors.

Run: .venv/bin/python -m bench.bench_cycle_time [--json PATH] [--motion config/sim/motion.toml]
     [--vision-images 5] [--write-plan config/zone_plan.toml] [--no-approach]

Inputs: the simulated station's layout (config/sim/world.toml: the robots' design base poses),
programs (config/sim/programs.toml: controller joints per posture), features
(config/features.toml: hole or surface per posture), the UP50N model (config/robots/up50n.toml),
the sensor (config/sensors/line_cross_v1.toml: image size, exposure_us), and the motion file
(config/sim/motion.toml), whose keys are:
- [robot] joint_speed_deg_s (6, top speeds), joint_accel_deg_s2 (6), speed_fraction (override,
  scales speeds and accelerations), settle_s (in position -> exposure), home_deg (start and end
  of every body), path_samples (points per joint-space move checked against the zones),
  approach_dwell_s (at an approach posture: from its "in position" to the start of the hop);
- [camera] transfer_mb_s (image payload rate), trigger_latency_s;
- [[zones]] name, robots, x_mm/y_mm/z_mm = [min, max] (a box in W), clearance_mm (a robot is in
  the zone when its flange point comes this close to the box).

Model: synchronous PTP moves in joint space, each joint a trapezoidal (or triangular) speed
profile, the move lasting as long as its slowest joint. At each posture: settle, the next CAN
joint vector (1/250 s), trigger latency, exposure, image transfer, then the vision (measured
here: median CPU time of `measure_hole` / `measure_surface_point` on sim-rendered images, one
thread, i.e. on a core of its own). The daemon's cycle (station/daemon/cycle.py) waits for the
vision before the next move (`cycle_s`); `cycle_pipelined_s` lets the vision of a posture run
during the next move.
Approach postures (station/approach.py; off with --no-approach): each move into a measuring
posture goes via its approach posture (the posture's controller joints minus
APPROACH_DELTA_DEG): the move to the via, approach_dwell_s, then the hop into the posture. The
via belongs to the posture's stop in the zone plan: the stop's zones are those of the via and
the posture, and the move's path samples run through the via.
Order: each robot's postures are a tour from home and back (nearest neighbour from each possible
first posture, then 2-opt on the move times); the --tours shortest of them and their reverses
are tried for every pair of robots that share a zone, and the pair with the shortest schedule
(interlock waits included) is kept (station/sequencer/order.py; tours ending at a posture
inside a zone are left out: the daemon's cycle leaves a robot parked at its last posture).
`--write-plan` writes those tours with their lock steps as the zone plan the daemon's cycle
follows (station/sequencer/guard.py). Interlock (station/sequencer/interlock.py): before a move a
robot takes the zones that the move crosses or its posture lies in, and gives them back once it
has arrived outside them; a robot waits while a neighbour holds the zone. The schedule is then
checked: no two robots in one zone at one time (`interlock_violations`, must be 0).

Keys (--json): cycle_s, cycle_pipelined_s, cycle_no_interlock_s, cycle_program_order_s (the
programs' own posture order, with the interlock), per_position_s and per_position_pipelined_s
(cycle over the most postures of one robot: the time per measuring position of a robot, as
AIMax quotes it), s_per_feature (cycle / 69, the station's rate, as NMS quotes it),
interlock_wait_s (all robots), interlock_wait_max_robot_s, interlock_violations,
move_median_s, stop_s_hole, stop_s_surface (the time at a posture), vision_hole_ms,
vision_surface_ms, transfer_s, exposure_s. Anchors printed beside them: Zeiss AIMax 1.8-3 s per
measuring position, NMS 200 features in 55 s (0.275 s per feature).
"""

from __future__ import annotations

import os
import time
import tomllib
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2
import numpy as np

from bench.bench_vision import random_sheet
from bench.common import parser, report
from sim_devices.camera_render import render_hole, render_surface
from station.approach import APPROACH_DELTA_DEG
from station.features import load_features
from station.geometry import from_rpy
from station.kinematics import fk_batch, load_robot_model
from station.sequencer.interlock import lock_steps, overlaps, plan_zones, zones_from_config
from station.sequencer.order import (
    Motion,
    Program,
    best_programs,
    candidate_tours,
    schedule,
    zone_plan_toml,
)
from station.vision import load_sensor_model, measure_hole, measure_surface_point

ROOT = Path(__file__).resolve().parents[1]
CAN_PERIOD_S = 1.0 / 250.0  # the next joint vector after "in position"
AIMAX_PER_POSITION_S = (1.8, 3.0)
NMS_FEATURES, NMS_S = 200, 55.0


def vision_times_ms(sensor, n: int) -> tuple[float, float]:
    """Median CPU ms (thread time: what a call takes on a core of its own, whatever else the
    machine runs) of measure_hole and measure_surface_point on freshly rendered images."""
    cv2.setNumThreads(1)
    rng = np.random.default_rng(2026)
    holes, surfaces = [], []
    for _ in range(n + 1):  # the first of each is a warm-up
        image = render_hole(sensor, random_sheet(rng), 12.0, rng)
        t0 = time.thread_time()
        measure_hole(image, sensor, 12.0)
        holes.append(1e3 * (time.thread_time() - t0))
        image = render_surface(sensor, random_sheet(rng), rng)
        t0 = time.thread_time()
        measure_surface_point(image, sensor)
        surfaces.append(1e3 * (time.thread_time() - t0))
    return float(np.median(holes[1:])), float(np.median(surfaces[1:]))


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--motion", type=Path, default=ROOT / "config" / "sim" / "motion.toml")
    p.add_argument("--vision-images", type=int, default=5)
    p.add_argument("--tours", type=int, default=6, help="shortest tours per robot tried")
    p.add_argument("--write-plan", type=Path, help="write the zone plan of the tours kept")
    p.add_argument("--no-approach", action="store_true", help="moves straight into postures")
    args = p.parse_args()
    delta_deg = 0.0 if args.no_approach else APPROACH_DELTA_DEG
    cfg = tomllib.loads(args.motion.read_text())
    rc, cam = cfg["robot"], cfg["camera"]
    f = float(rc["speed_fraction"])
    motion = Motion(
        np.array(rc["joint_speed_deg_s"], float) * f, np.array(rc["joint_accel_deg_s2"], float) * f
    )
    home = np.array(rc["home_deg"], float)
    approach_dwell_s = float(rc["approach_dwell_s"])
    zones = zones_from_config(cfg.get("zones", []))
    world = tomllib.loads((ROOT / "config" / "sim" / "world.toml").read_text())
    programs_cfg = tomllib.loads((ROOT / "config" / "sim" / "programs.toml").read_text())
    features = load_features(ROOT / "config" / "features.toml")
    model = load_robot_model(ROOT / "config" / "robots" / "up50n.toml")
    sensor = load_sensor_model(ROOT / "config" / "sensors" / "line_cross_v1.toml")

    exposure_s = sensor.exposure.exposure_us * 1e-6
    transfer_s = sensor.camera.width_px * sensor.camera.height_px / (cam["transfer_mb_s"] * 1e6)
    vision_hole_ms, vision_surface_ms = vision_times_ms(sensor, args.vision_images)
    base_stop_s = (
        float(rc["settle_s"]) + CAN_PERIOD_S + cam["trigger_latency_s"] + exposure_s + transfer_s
    )
    samples = np.linspace(0.0, 1.0, int(rc["path_samples"]))

    def flange_w(H_w_b: np.ndarray, q_deg: np.ndarray) -> np.ndarray:
        q = model.joints_from_controller(np.radians(np.atleast_2d(q_deg)))
        return (H_w_b @ fk_batch(model, q))[:, :3, 3]

    def build(
        robot: str, H_w_b: np.ndarray, q_deg: np.ndarray, kinds: list[str], numbers, order
    ) -> Program:
        stops_q = [q_deg[j - 1] for j in order[1:-1]] + [home]
        # the way in to each stop: its approach posture (none for the way home)
        vias = [q - delta_deg for q in stops_q[:-1]] + [home]
        prev = [home] + stops_q[:-1]
        moves = [
            motion.time_s(a, v) + (approach_dwell_s + motion.time_s(v, b) if delta_deg else 0.0)
            for a, v, b in zip(prev, vias, stops_q, strict=True)
        ]
        path_pts = [
            np.vstack(
                [
                    flange_w(H_w_b, a + samples[:, None] * (v - a)),
                    flange_w(H_w_b, v + samples[:, None] * (b - v)),
                ]
            )
            for a, v, b in zip(prev, vias, stops_q, strict=True)
        ]
        stop_pts = [flange_w(H_w_b, np.array([v, q])) for v, q in zip(vias, stops_q, strict=True)]
        plan = plan_zones(zones, robot, path_pts, stop_pts)
        vis = [
            (vision_hole_ms if kinds[j - 1] == "hole" else vision_surface_ms) / 1e3
            for j in order[1:-1]
        ] + [0.0]
        stops = [base_stop_s] * (len(stops_q) - 1) + [0.0]
        postures = [numbers[j - 1] for j in order[1:-1]]
        return Program(robot, postures, moves, stops, vis, plan, lock_steps(plan))

    tours, originals, robots = {}, {}, []
    for r in world["robots"]:
        name = r["name"]
        d = r["H_w_b_design"]
        H_w_b = from_rpy(*np.radians(d["rpy_deg"]), d["xyz_mm"])
        rows = sorted(
            (x for x in programs_cfg["postures"] if x["robot"] == name), key=lambda x: x["posture"]
        )
        q = np.array([x["joints_deg"] for x in rows], float)
        by_posture = {ft.posture: ft.kind for ft in features.for_robot(name)}
        kinds = [by_posture[x["posture"]] for x in rows]
        numbers = [x["posture"] for x in rows]
        nodes = [home, *q]
        cost = np.array([[motion.time_s(a, b) for b in nodes] for a in nodes])
        tours[name] = [
            build(name, H_w_b, q, kinds, numbers, order)
            for order in candidate_tours(cost, args.tours)
        ]
        originals[name] = build(name, H_w_b, q, kinds, numbers, list(range(len(nodes))) + [0])
        robots.append(name)

    progs = best_programs(tours, zones)
    if args.write_plan:
        source = f"bench/bench_cycle_time.py --tours {args.tours}, {args.motion.name}"
        args.write_plan.write_text(zone_plan_toml(progs, zones, source))
    run = schedule(progs, pipelined=False, interlock=True)
    piped = schedule(progs, pipelined=True, interlock=True)
    free = schedule(progs, pipelined=False, interlock=False)
    original = schedule([originals[r] for r in robots], pipelined=False, interlock=True)
    violations = len(overlaps(run["intervals"])) + len(overlaps(piped["intervals"]))
    most = max(len(pr.moves_s) - 1 for pr in progs)
    n_features = len(features.features)
    figures = {
        "cycle_s": run["makespan"],
        "cycle_pipelined_s": piped["makespan"],
        "cycle_no_interlock_s": free["makespan"],
        "cycle_program_order_s": original["makespan"],
        "per_position_s": run["makespan"] / most,
        "per_position_pipelined_s": piped["makespan"] / most,
        "s_per_feature": run["makespan"] / n_features,
        "interlock_wait_s": sum(run["waits"].values()),
        "interlock_wait_max_robot_s": max(run["waits"].values()),
        "interlock_violations": float(violations),
        "move_median_s": float(np.median([m for pr in progs for m in pr.moves_s[:-1]])),
        "stop_s_hole": base_stop_s + vision_hole_ms / 1e3,
        "stop_s_surface": base_stop_s + vision_surface_ms / 1e3,
        "vision_hole_ms": vision_hole_ms,
        "vision_surface_ms": vision_surface_ms,
        "transfer_s": transfer_s,
        "exposure_s": exposure_s,
    }
    for pr in progs:
        zone_steps = sum(1 for m, s in zip(pr.plan.moves, pr.plan.stops, strict=True) if m | s)
        print(
            f"{pr.robot}: {len(pr.moves_s) - 1} postures, moves {sum(pr.moves_s):.2f} s, "
            f"{zone_steps} steps in a zone, waited {run['waits'][pr.robot]:.2f} s"
        )
    report(f"cycle time, {n_features} features, motion {args.motion.name}", figures, args.json)
    print(
        f"per measuring position: {figures['per_position_s']:.2f} s "
        f"({figures['per_position_pipelined_s']:.2f} s with the vision during the next move); "
        f"Zeiss AIMax {AIMAX_PER_POSITION_S[0]}-{AIMAX_PER_POSITION_S[1]} s per measuring position"
    )
    print(
        f"station: {n_features} features in {figures['cycle_s']:.1f} s = "
        f"{figures['s_per_feature']:.3f} s per feature; "
        f"NMS {NMS_FEATURES} features in {NMS_S:.0f} s = {NMS_S / NMS_FEATURES:.3f} s per feature"
    )


if __name__ == "__main__":
    main()
