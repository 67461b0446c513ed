"""Vision accuracy against rendered truth, and measurement time, on one core at 1280×1024.

Sensor: config/sensors/line_cross_v1.toml. Images from sim_devices/camera_render.py with noise
(shot, read, speckle) on; the estimator never sees the truth.
- holes: `--holes` poses, Ø uniform 5-30 mm, standoff 200 ± 20 mm, tilt uniform 0-30° about a
  random in-plane axis, centre ±3 mm off the axis, random spin, 0.8 mm sheet (its wall shows
  inside the rim); error = |centre - truth| (mm);
  baseline = ellipse-centre estimate on the same edge points (`HoleResult.baseline_centre_s_mm`);
- surface points: `--surfaces` planes, same standoff/tilt ranges; truth = laser axis ∩ plane;
- spheres: `--plates` sphere-plate images, Ø10 mm spheres placed as station/vision/sphere.py says,
  each plate moved by a random rigid motion (≤ 0.25° per axis, ≤ 0.3 mm per axis);
- times: median over all images of the first call on each freshly rendered image (`*_time_*`)
  and of a second call on the same image (`*_warm_*`, caches warm); cv2 and BLAS on one thread;
  `*_cpu_median_ms`: the process CPU time of the first call (what a loaded machine does not
  inflate as much as the wall time);
- `--save PATH` writes every measured number (centres, normals, diameters, per image, NaN where
  not measured) to an .npy file; `--against PATH` compares this run's numbers with such a file
  of another tree (same seed and sizes, hence the same images): max_diff_vs_reference (mm, or
  unit-normal components) and measured_differently (images measured in one and not the other).

Run: .venv/bin/python -m bench.bench_vision [--json PATH] [--save PATH] [--against PATH]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time
from pathlib import Path

import cv2
import numpy as np

from bench.common import parser, report
from sim_devices.camera_render import render_hole, render_spheres, render_surface
from station.geometry import compose, from_axis_angle, from_rpy, transform_points
from station.vision import (
    load_sensor_model,
    measure_hole,
    measure_spheres,
    measure_surface_point,
)

SENSOR = Path(__file__).resolve().parents[1] / "config" / "sensors" / "line_cross_v1.toml"
SPHERE_RADIUS_MM = 5.0
PLATE_CENTRES_S = np.array([[-15.0, 2.2, 199.0], [15.0, 2.2, 199.0], [3.2, -25.0, 199.0]])
PLATE_S = from_rpy(np.pi, 0.0, 0.0, (0.0, 0.0, 211.0))
SPHERE_EXPOSURE_US = 300.0


def random_sheet(rng: np.random.Generator) -> np.ndarray:
    az = rng.uniform(0.0, 2 * np.pi)
    tilt = np.radians(rng.uniform(0.0, 30.0))
    t = (rng.uniform(-3, 3), rng.uniform(-3, 3), 200.0 + rng.uniform(-20, 20))
    axis = np.array([np.cos(az), np.sin(az), 0.0]) * tilt
    return compose(
        from_axis_angle(axis, t), from_rpy(np.pi, 0.0, rng.uniform(0, 2 * np.pi), (0, 0, 0))
    )


CPU_MS: dict[str, list[float]] = {"hole": [], "surface": [], "sphere": []}


def timed(fn, *args):
    """Result of fn(*args), the time (ms) of that first call on a fresh image, and the time of
    a second call on the same image (caches warm); the first call's CPU time goes to CPU_MS."""
    c0 = time.process_time()
    t0 = time.perf_counter()
    out = fn(*args)
    t1 = time.perf_counter()
    c1 = time.process_time()
    fn(*args)
    t2 = time.perf_counter()
    kind = {measure_hole: "hole", measure_surface_point: "surface"}.get(fn, "sphere")
    CPU_MS[kind].append(1e3 * (c1 - c0))
    return out, 1e3 * (t1 - t0), 1e3 * (t2 - t1)


def numbers(result) -> list[float]:
    """The measured numbers of one result (NaN where it was not measured)."""
    names = ("centre_s_mm", "normal_s", "diameter_mm", "baseline_centre_s_mm", "point_s_mm")
    sizes = {"diameter_mm": 1}
    out: list[float] = []
    for name in names:
        if hasattr(result, name):
            value = getattr(result, name)
            size = sizes.get(name, 3)
            out += [np.nan] * size if value is None else list(np.ravel(value).astype(float))
    return out


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--holes", type=int, default=100)
    p.add_argument("--surfaces", type=int, default=40)
    p.add_argument("--plates", type=int, default=20)
    p.add_argument("--seed", type=int, default=2026)
    p.add_argument("--save", type=Path, metavar="PATH", help="write the measured numbers (.npy)")
    p.add_argument("--against", type=Path, metavar="PATH", help="compare with a --save file")
    args = p.parse_args()
    cv2.setNumThreads(1)
    sensor = load_sensor_model(SENSOR)
    rng = np.random.default_rng(args.seed)
    measure_hole(render_hole(sensor, random_sheet(rng), 10.0, rng), sensor, 10.0)  # warm-up

    measured: list[list[float]] = []
    err, base, ddiam, dnorm, t_hole, w_hole, hole_failed = [], [], [], [], [], [], 0
    for _ in range(args.holes):
        H = random_sheet(rng)
        d = rng.uniform(5.0, 30.0)
        r, ms, warm = timed(measure_hole, render_hole(sensor, H, d, rng), sensor, d)
        t_hole.append(ms)
        w_hole.append(warm)
        measured.append(numbers(r))
        if not r.ok:
            hole_failed += 1
            print(f"hole not measured: {r.quality.reason} {r.quality.detail}")
            continue
        err.append(np.linalg.norm(r.centre_s_mm - H[:3, 3]))
        base.append(np.linalg.norm(r.baseline_centre_s_mm - H[:3, 3]))
        ddiam.append(abs(r.diameter_mm - d))
        dnorm.append(np.degrees(np.arccos(min(1.0, float(r.normal_s @ H[:3, 2])))))

    s_err, s_norm, t_surf, w_surf, surf_failed = [], [], [], [], 0
    for _ in range(args.surfaces):
        H = random_sheet(rng)
        r, ms, warm = timed(measure_surface_point, render_surface(sensor, H, rng), sensor)
        t_surf.append(ms)
        w_surf.append(warm)
        measured.append(numbers(r))
        if not r.ok:
            surf_failed += 1
            print(f"surface point not measured: {r.quality.reason} {r.quality.detail}")
            continue
        n = H[:3, 2]
        truth = np.linalg.solve(
            np.vstack([sensor.plane_normals, n]), np.r_[sensor.plane_offsets_mm, n @ H[:3, 3]]
        )
        s_err.append(np.linalg.norm(r.point_s_mm - truth))
        s_norm.append(np.degrees(np.arccos(min(1.0, float(r.normal_s @ n)))))

    sp_err, t_sph, w_sph, sph_failed = [], [], [], 0
    for _ in range(args.plates):
        D = from_axis_angle(np.radians(rng.uniform(-0.25, 0.25, 3)), rng.uniform(-0.3, 0.3, 3))
        C = transform_points(D, PLATE_CENTRES_S)
        image = render_spheres(
            sensor, C, SPHERE_RADIUS_MM, rng, H_s_plate=D @ PLATE_S, exposure_us=SPHERE_EXPOSURE_US
        )
        results, ms, warm = timed(measure_spheres, image, sensor, SPHERE_RADIUS_MM, 3)
        t_sph.append(ms)
        w_sph.append(warm)
        for r in results:
            measured.append(numbers(r))
            if not r.ok:
                sph_failed += 1
                print(f"sphere not measured: {r.quality.reason} {r.quality.detail}")
                continue
            sp_err.append(np.min(np.linalg.norm(C - r.centre_s_mm, axis=1)))

    figures = {
        "hole_center_error_mean_mm": float(np.mean(err)),
        "hole_center_error_max_mm": float(np.max(err)),
        "baseline_center_error_mean_mm": float(np.mean(base)),
        "baseline_center_error_max_mm": float(np.max(base)),
        "hole_diameter_error_max_mm": float(np.max(ddiam)),
        "hole_normal_error_max_deg": float(np.max(dnorm)),
        "hole_not_measured": float(hole_failed),
        "surface_point_error_mean_mm": float(np.mean(s_err)),
        "surface_point_error_max_mm": float(np.max(s_err)),
        "surface_normal_error_max_deg": float(np.max(s_norm)),
        "surface_not_measured": float(surf_failed),
        "sphere_center_error_mean_mm": float(np.mean(sp_err)),
        "sphere_center_error_max_mm": float(np.max(sp_err)),
        "sphere_not_measured": float(sph_failed),
        "hole_time_median_ms": float(np.median(t_hole)),
        "surface_time_median_ms": float(np.median(t_surf)),
        "sphere_time_median_ms": float(np.median(t_sph)),
        "hole_time_warm_median_ms": float(np.median(w_hole)),
        "surface_time_warm_median_ms": float(np.median(w_surf)),
        "sphere_time_warm_median_ms": float(np.median(w_sph)),
    } | {f"{kind}_cpu_median_ms": float(np.median(ms)) for kind, ms in CPU_MS.items() if ms}
    flat = np.array([x for row in measured for x in row])
    if args.save:
        np.save(args.save, flat)
    if args.against:
        ref = np.load(args.against)
        if ref.shape != flat.shape:
            raise SystemExit(f"--against {args.against}: {ref.size} numbers, this run {flat.size}")
        both = np.isfinite(ref) & np.isfinite(flat)
        figures["max_diff_vs_reference"] = float(np.max(np.abs(ref - flat)[both], initial=0.0))
        figures["measured_differently"] = float(
            np.count_nonzero(np.isfinite(ref) != np.isfinite(flat))
        )
    title = (
        f"vision vs rendered truth: {args.holes} holes, {args.surfaces} surfaces, "
        f"{args.plates} sphere plates (seed {args.seed}, one thread)"
    )
    report(title, figures, args.json)


if __name__ == "__main__":
    main()
