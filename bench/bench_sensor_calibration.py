"""Sensor local calibration bench: true sensors, rendered board views, calibrated, compared.

The true sensors are the units of a simulated world (`--world`, default config/sim/world.toml:
each robot's `sensor_truth`, drawn within the manufacturing tolerances by bench/draw_world.py
with `perturbed_sensor` below), or with `--random-units N` N units drawn here from `--seed`:
the nominal file (config/sensors/line_cross_v1.toml) with deviations uniform within the
issue's tolerances: focal length ±0.5 % (lens focal tolerance and its seating), aspect ±0.01 %,
principal point ±5 px (sensor die placement and lens centring), distortion of the lens class
k1 ±10 %, k2 ±20 % (same design, unit spread), decentring p1, p2 ±3e-4, k3 0 (the design has
none), each laser plane tilted ±0.1° about a random axis through the projector and shifted
±0.2 mm (line generator mounting). The board is the world's true board (its
`board_truth_file`, config/sim/calibration_board.toml).

The planned views (station/sensorcal/planning.py; the station's procedure visits each once,
`--passes` visits each that many times) are reached with a robot pose error (±0.5 mm, ±0.1°)
and captured through the real camera driver over TCP from the sim camera, two frames per view:
ring light only (the board) and laser only (the stripes). Then station/sensorcal calibrates,
and its result is compared with the truth. Holes rendered with the true sensor
(sim_devices/camera_render.py, which takes a per-sensor model) are measured with the calibrated
model, with the nominal file and, for the vision's own error floor, with the true model.
Station time per sensor: the world's move time per view plus two frames.

    .venv/bin/python -m bench.bench_sensor_calibration --holes 10 --json PATH
    .venv/bin/python -m bench.bench_sensor_calibration --world config/sim/world_b.toml --json PATH
"""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import numpy as np

from bench.bench_vision import random_sheet
from bench.common import parser, report
from drivers.base import LinkConfig
from drivers.camera import Lights, NetworkCamera, NetworkCameraConfig
from sim_devices.board_render import (
    BoardTruth,
    SensorTruth,
    load_board_truth,
    render_board,
)
from sim_devices.camera_render import render_hole
from sim_devices.sim_camera import SimCamera, SimLights
from sim_devices.world import true_sensor
from sim_devices.world_config import load_world_config
from station.calibration.sensor_procedure import LASER_EXPOSURE_US, RING_EXPOSURE_US
from station.geometry import compose, from_axis_angle, invert
from station.sensorcal.board import load_board
from station.sensorcal.calibrate import CapturedView, calibrate_sensor
from station.sensorcal.planning import plan_views
from station.sensorcal.record import to_sensor_model
from station.vision.hole import measure_hole
from station.vision.sensor import SensorModel, load_sensor_model

ROOT = Path(__file__).resolve().parents[1]
NOMINAL = ROOT / "config/sensors/line_cross_v1.toml"
BOARDS = ROOT / "config/boards.toml"
BOARD_TRUTH = ROOT / "config/sim/calibration_board.toml"
WORLD = ROOT / "config/sim/world.toml"
LINK = LinkConfig(timeout_s=60.0, connect_timeout_s=10.0)


def perturbed_sensor(nominal: SensorModel, rng: np.random.Generator) -> SensorModel:
    """A true unit: the nominal sensor with deviations drawn within the tolerances above."""
    d = nominal.model_dump()
    c = d["camera"]
    scale = 1.0 + rng.uniform(-0.005, 0.005)
    c["fx_px"] *= scale
    c["fy_px"] *= scale * (1.0 + rng.uniform(-1e-4, 1e-4))
    c["cx_px"] += rng.uniform(-5.0, 5.0)
    c["cy_px"] += rng.uniform(-5.0, 5.0)
    c["k1"] *= 1.0 + rng.uniform(-0.1, 0.1)
    c["k2"] *= 1.0 + rng.uniform(-0.2, 0.2)
    c["p1"] = rng.uniform(-3e-4, 3e-4)
    c["p2"] = rng.uniform(-3e-4, 3e-4)
    o = np.array(nominal.laser_sheet.origin_mm)
    for plane in d["lasers"]:
        n = np.array(plane["normal"])
        miss = plane["offset_mm"] - n @ o
        axis = np.cross(n, rng.normal(size=3))
        axis /= np.linalg.norm(axis)
        n2 = from_axis_angle(axis * np.radians(rng.uniform(-0.1, 0.1)))[:3, :3] @ n
        plane["normal"] = tuple(n2)
        plane["offset_mm"] = float(n2 @ o + miss + rng.uniform(-0.2, 0.2))
    return SensorModel.model_validate(d)


def robot_error(rng: np.random.Generator) -> np.ndarray:
    """Pose error of the robot reaching a planned view (±0.1°, ±0.5 mm)."""
    axis = rng.normal(size=3)
    axis *= np.radians(rng.uniform(-0.1, 0.1)) / np.linalg.norm(axis)
    return from_axis_angle(axis, rng.uniform(-0.5, 0.5, 3))


async def capture_views(
    truth: SensorTruth, board: BoardTruth, poses: dict[str, np.ndarray], seed: int
) -> list[CapturedView]:
    """Both frames of every view through NetworkCamera ↔ SimCamera (protocol version 2)."""
    state = {"H_s_b": np.eye(4)}
    rng = np.random.default_rng(seed)

    def render(exposure_us: float, lights: SimLights | None = None) -> np.ndarray:
        lights = lights or SimLights()
        return render_board(
            truth, board, state["H_s_b"], rng,
            exposure_us=exposure_us, laser=lights.laser, ring=lights.ring,
        )  # fmt: skip

    sim = SimCamera(render)
    await sim.start()
    camera = NetworkCamera(NetworkCameraConfig(host="127.0.0.1", port=sim.port, link=LINK))
    await camera.connect()
    views = []
    try:
        for name, H_s_b in poses.items():
            state["H_s_b"] = H_s_b
            ring = await camera.capture(exposure_us=RING_EXPOSURE_US, lights=Lights(False, True))
            laser = await camera.capture(exposure_us=LASER_EXPOSURE_US, lights=Lights(True, False))
            views.append(CapturedView(name, ring.image, laser.image))
    finally:
        await camera.close()
        await sim.stop()
    return views


def world_units(
    path: Path, robots: list[str] | None
) -> tuple[dict[str, SensorModel], BoardTruth, float]:
    """The world's true sensors (robot name → model), its true board and the station time of
    one view (s: a move and two frames, the world's clock)."""
    world = load_world_config(path)
    base = path.parent
    if world.boards_file is None or world.board_truth_file is None:
        raise SystemExit(f"{path}: boards_file and board_truth_file are required")
    names = [r.name for r in world.robots]
    unknown = sorted(set(robots or []) - set(names))
    if unknown:
        raise SystemExit(f"--robots: {unknown} not in {path} (robots {names})")
    units = {
        r.name: true_sensor(load_sensor_model(base / r.sensor_file), r.sensor_truth)
        for r in world.robots
        if robots is None or r.name in robots
    }
    board = load_board_truth(base / world.boards_file, base / world.board_truth_file)
    return units, board, world.clock.move_s + 2 * world.clock.image_s


def plane_errors(truth: SensorModel, got: SensorModel) -> tuple[list[float], list[float]]:
    """Per plane: angle between normals (deg), offset difference at the standoff point (mm)."""
    angles, offsets = [], []
    aim, _ = truth.laser_axis
    for t, g in zip(truth.lasers, got.lasers, strict=True):
        nt, ng = np.array(t.normal), np.array(g.normal)
        angles.append(float(np.degrees(np.arccos(np.clip(nt @ ng, -1.0, 1.0)))))
        # distance between the planes along the true normal, at the aim point of the truth
        p_on_got = aim - (ng @ aim - g.offset_mm) * ng
        offsets.append(abs(float(nt @ p_on_got - t.offset_mm)))
    return angles, offsets


def hole_errors(
    truth: SensorModel, models: dict[str, SensorModel], n: int, rng: np.random.Generator
) -> dict[str, list[float]]:
    """Centre errors (mm) of n holes rendered with the truth, measured with each model."""
    out: dict[str, list[float]] = {k: [] for k in models}
    for _ in range(n):
        H = random_sheet(rng)
        image = render_hole(truth, H, 10.0, rng)
        for key, model in models.items():
            r = measure_hole(image, model, 10.0)
            if r.ok:
                out[key].append(float(np.linalg.norm(r.centre_s_mm - H[:3, 3])))
    return out


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--world", type=Path, default=WORLD, help="world file of the true units")
    p.add_argument("--robots", help="comma-separated robots of the world (default: all)")
    p.add_argument("--random-units", type=int, default=0, help="N units drawn instead")
    p.add_argument("--holes", type=int, default=20, help="hole images per unit (0: none)")
    p.add_argument("--seed", type=int, default=15)
    p.add_argument("--tilt-deg", type=float, default=22.0, help="tilt of the planned views")
    p.add_argument("--passes", type=int, default=1, help="visits of each planned view")
    args = p.parse_args()
    nominal = load_sensor_model(NOMINAL)
    board = load_board(BOARDS)
    robots = None if args.robots is None else args.robots.split(",")
    if args.random_units:
        units = {
            f"unit{k}": perturbed_sensor(nominal, np.random.default_rng([args.seed, k]))
            for k in range(args.random_units)
        }
        board_truth, view_s = load_board_truth(BOARDS, BOARD_TRUTH), float("nan")
    else:
        units, board_truth, view_s = world_units(args.world, robots)
    plan = plan_views(nominal, board, tilt_deg=args.tilt_deg)
    rows: dict[str, list[float]] = {}

    def add(key: str, *values: float) -> None:
        rows.setdefault(key, []).extend(values)

    t_start = time.perf_counter()
    for unit, (name, truth) in enumerate(units.items()):
        rng = np.random.default_rng([args.seed, unit, 1])
        poses = {
            f"{v.name}p{k}": invert(compose(v.H_b_s, robot_error(rng)))
            for k in range(args.passes)
            for v in plan
        }
        t0 = time.perf_counter()
        views = asyncio.run(
            capture_views(SensorTruth.from_model(truth), board_truth, poses, args.seed + unit)
        )
        t1 = time.perf_counter()
        record = calibrate_sensor(views, nominal, board)
        t2 = time.perf_counter()
        got = to_sensor_model(record, nominal)
        tc, gc = truth.camera, got.camera
        angles, offsets = plane_errors(truth, got)
        cov = record.intrinsics_covariance
        sigma = [float("nan")] * 4 if cov is None else [float(np.sqrt(cov[i][i])) for i in range(4)]
        add("reprojection_rms_px", record.reprojection_rms_px)
        add(
            "focal_error_pct",
            100 * abs(gc.fx_px / tc.fx_px - 1),
            100 * abs(gc.fy_px / tc.fy_px - 1),
        )
        add("principal_point_error_px", float(np.hypot(gc.cx_px - tc.cx_px, gc.cy_px - tc.cy_px)))
        add("laser_plane_angle_error_deg", *angles)
        add("laser_plane_offset_error_mm", *offsets)
        add("sigma_fx_pct", 100 * sigma[0] / gc.fx_px)
        add("sigma_principal_point_px", float(np.hypot(sigma[2], sigma[3])))
        for f in record.compared:
            add(f"{f.method}_rms_px", f.rms_px)
            add(f"{f.method}_focal_error_pct", 100 * abs(f.fx_px / tc.fx_px - 1))
        add("capture_s_per_unit", t1 - t0)
        add("calibrate_s_per_unit", t2 - t1)
        print(
            f"{name}: kept {record.method}, rms {record.reprojection_rms_px:.4f} px, "
            f"fx {gc.fx_px:.2f} (true {tc.fx_px:.2f}), cx {gc.cx_px:.3f} ({tc.cx_px:.3f}), "
            f"cy {gc.cy_px:.3f} ({tc.cy_px:.3f}), planes {np.round(angles, 5)} deg "
            f"{np.round(offsets, 5)} mm, laser points {[pl.n_points for pl in record.lasers]}, "
            f"compared {[(f.method, round(f.rms_px, 5)) for f in record.compared]}, "
            f"σ(fx) {100 * sigma[0] / gc.fx_px:.4f} %, "
            f"σ(cx, cy) {sigma[2]:.3f}, {sigma[3]:.3f} px, "
            f"bow {record.board_bow_mm} mm, σ(plane offset) "
            f"{[round(pl.sigma_offset_mm, 5) for pl in record.lasers]} mm",
            flush=True,
        )
        if args.holes:
            models = {"calibrated": got, "nominal": nominal, "truth": truth}
            errs = hole_errors(truth, models, args.holes, rng)
            for key, values in errs.items():
                add(f"hole_center_error_{key}_mm", *values)
    figures: dict[str, float] = {}
    for key in (
        "reprojection_rms_px",
        "focal_error_pct",
        "principal_point_error_px",
        "laser_plane_angle_error_deg",
        "laser_plane_offset_error_mm",
    ):
        figures[key] = max(rows[key])  # the worst unit (worst plane) against the goal
    figures["laser_plane_offset_error_median_mm"] = float(
        np.median(rows["laser_plane_offset_error_mm"])
    )
    if args.holes:
        cal, nom = rows["hole_center_error_calibrated_mm"], rows["hole_center_error_nominal_mm"]
        figures["hole_center_error_mean_mm"] = float(np.mean(cal))
        figures["hole_center_error_max_mm"] = float(np.max(cal))
        figures["hole_center_error_nominal_mean_mm"] = float(np.mean(nom))
        figures["hole_center_error_nominal_max_mm"] = float(np.max(nom))
        # the vision's own floor: the same images measured with the true sensor model
        tru = rows["hole_center_error_truth_mm"]
        figures["hole_center_error_truth_model_mean_mm"] = float(np.mean(tru))
        figures["hole_center_error_truth_model_max_mm"] = float(np.max(tru))
        figures["holes_measured"] = float(len(cal))
    for key in ("sigma_fx_pct", "sigma_principal_point_px", "opencv_rms_px",
                "bundle_adjustment_rms_px", "opencv_focal_error_pct",
                "bundle_adjustment_focal_error_pct", "capture_s_per_unit",
                "calibrate_s_per_unit"):  # fmt: skip
        figures[key] = float(np.max(rows[key]))
    figures["units"] = float(len(units))
    figures["views_per_unit"] = float(len(plan) * args.passes)
    # station time of one sensor's procedure: every view's move and its two frames
    figures["procedure_station_time_s"] = view_s * len(plan) * args.passes
    figures["wall_s"] = time.perf_counter() - t_start
    report(
        "sensor local calibration (worst unit)",
        figures,
        args.json,
        {"world": None if args.random_units else str(args.world), "units": list(units)},
    )


if __name__ == "__main__":
    main()
