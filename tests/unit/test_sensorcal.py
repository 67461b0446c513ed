"""Sensor local calibration: board renderer, detection, intrinsics, laser planes, record."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from sim_devices.board_render import SensorTruth, load_board_truth, render_board
from station.geometry import compose, from_axis_angle, invert
from station.sensorcal.board import load_board
from station.sensorcal.calibrate import choose
from station.sensorcal.detect import BoardView, detect_board
from station.sensorcal.errors import SensorCalibrationError
from station.sensorcal.intrinsics import (
    bow_shape,
    bundle_adjust,
    calibrate_opencv,
    check_view_geometry,
    refuse_outlier_views,
)
from station.sensorcal.laser import fit_laser_plane, pixels_on_board, stripe_pixels
from station.sensorcal.planning import plan_views
from station.sensorcal.record import SensorCalibrationRecord, to_sensor_model
from station.vision.sensor import SensorModel, load_sensor_model

ROOT = Path(__file__).resolve().parents[2]
BOARDS = ROOT / "config/boards.toml"
NOMINAL = load_sensor_model(ROOT / "config/sensors/line_cross_v1.toml")
BOARD = load_board(BOARDS)
BOARD_TRUTH = load_board_truth(BOARDS, ROOT / "config/sim/calibration_board.toml")


def small_sensor() -> SensorModel:
    """The nominal sensor binned 2×2 (640×512, same field of view): 4× faster to render."""
    d = NOMINAL.model_dump()
    c = d["camera"]
    c.update(width_px=640, height_px=512)
    for k in ("fx_px", "fy_px"):
        c[k] /= 2.0
    c["cx_px"], c["cy_px"] = (c["cx_px"] + 0.5) / 2 - 0.5, (c["cy_px"] + 0.5) / 2 - 0.5
    return SensorModel.model_validate(d)


def true_camera() -> tuple[np.ndarray, np.ndarray]:
    K = NOMINAL.camera_matrix.copy()
    K[0, 0] *= 1.003
    K[1, 1] *= 1.003
    K[0, 2] += 3.1
    K[1, 2] -= 2.4
    return K, NOMINAL.dist_coeffs * 1.05 + np.array([0, 0, 1e-4, -1e-4, 0])


def synthetic_views(rng: np.random.Generator, noise_px: float = 0.02) -> list[BoardView]:
    """Corner pixels of the planned views, projected by OpenCV with the true camera + noise."""
    K, dist = true_camera()
    rows, cols = NOMINAL.image_shape
    views = []
    for v in plan_views(NOMINAL, BOARD):
        H = invert(v.H_b_s)
        rvec = cv2.Rodrigues(H[:3, :3])[0]
        uv, _ = cv2.projectPoints(BOARD.corners_b_mm, rvec, H[:3, 3], K, dist)
        uv = uv.reshape(-1, 2) + noise_px * rng.standard_normal((len(BOARD.corners_b_mm), 2))
        inside = (uv[:, 0] > 5) & (uv[:, 0] < cols - 5) & (uv[:, 1] > 5) & (uv[:, 1] < rows - 5)
        ids = np.flatnonzero(inside)
        views.append(BoardView(v.name, ids, uv[inside], BOARD.corners_b_mm[ids]))
    return views


def test_board_renderer_projection_matches_opencv_equations() -> None:
    """The board renderer's optics (the sim's) agree with OpenCV's projectPoints to 1e-6 px
    (both ways)."""
    optics = SensorTruth.from_model(NOMINAL).optics
    rng = np.random.default_rng(1)
    P = np.column_stack([rng.uniform(-50, 50, (200, 2)), rng.uniform(150, 300, 200)])
    ours = optics.project(P)
    cv, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), NOMINAL.camera_matrix,
                              NOMINAL.dist_coeffs)  # fmt: skip
    np.testing.assert_allclose(ours, cv.reshape(-1, 2), atol=1e-6)
    rays = optics.pixel_rays(ours)
    np.testing.assert_allclose(rays[:, :2], P[:, :2] / P[:, 2:], atol=1e-9)


def test_rendered_board_is_detected_at_its_true_corners() -> None:
    sensor = small_sensor()
    truth = SensorTruth.from_model(sensor)
    H_s_b = invert(plan_views(sensor, BOARD)[1].H_b_s)
    image = render_board(truth, BOARD_TRUTH, H_s_b, np.random.default_rng(2), exposure_us=600)
    view = detect_board(image, BOARD, "v01")
    P = BOARD.corners_b_mm[view.ids] * BOARD_TRUTH.scale
    expected = truth.optics.project(P @ H_s_b[:3, :3].T + H_s_b[:3, 3])
    err = np.linalg.norm(view.corners_px - expected, axis=1)
    assert len(view.ids) >= 40
    # 2×2 binned sensor: the 1 mm corner-to-marker gap is only 7 px here (0.024 px RMS at full
    # resolution in bench/bench_sensor_calibration.py)
    assert float(np.sqrt(np.mean(err**2))) < 0.1
    assert err.max() < 0.2
    # With a camera model (the nominal, 5 px off in cx) the corners ChArUco missed by the image
    # border are predicted and refined too, as accurate as the others.
    K = sensor.camera_matrix.copy()
    K[0, 2] += 5.0
    more = detect_board(image, BOARD, "v01", camera=(K, sensor.dist_coeffs))
    assert set(view.ids) < set(more.ids)
    assert len(more.ids) >= len(view.ids) + 10
    P = BOARD.corners_b_mm[more.ids] * BOARD_TRUTH.scale
    expected = truth.optics.project(P @ H_s_b[:3, :3].T + H_s_b[:3, 3])
    err = np.linalg.norm(more.corners_px - expected, axis=1)
    assert float(np.sqrt(np.mean(err**2))) < 0.1
    assert err.max() < 0.2
    rows, cols = image.shape
    assert np.all((more.corners_px > 5) & (more.corners_px < (cols - 6, rows - 6)))


def test_no_board_is_a_clear_error_naming_the_view() -> None:
    with pytest.raises(SensorCalibrationError, match="view v07: board not found") as err:
        detect_board(np.full((512, 640), 30, np.uint8), BOARD, "v07")
    assert err.value.views == ("v07",)


def test_opencv_and_bundle_adjustment_recover_the_camera() -> None:
    views = synthetic_views(np.random.default_rng(3))
    K, _ = true_camera()
    cv_fit = calibrate_opencv(views, (NOMINAL.camera.width_px, NOMINAL.camera.height_px))
    ba_fit = bundle_adjust(views, NOMINAL.camera_matrix, NOMINAL.dist_coeffs)
    for fit in (cv_fit, ba_fit):
        assert fit.rms_px == pytest.approx(0.02 * np.sqrt(2), rel=0.15)
        assert abs(fit.camera_matrix[0, 0] / K[0, 0] - 1) < 2e-4
        assert np.hypot(*(fit.camera_matrix[:2, 2] - K[:2, 2])) < 0.3
    assert ba_fit.covariance is not None
    assert ba_fit.covariance.shape == (8, 8)
    sigma_fx = float(np.sqrt(ba_fit.covariance[0, 0]))
    assert abs(ba_fit.camera_matrix[0, 0] - K[0, 0]) < 5 * sigma_fx
    assert choose(cv_fit, ba_fit).rms_px <= min(cv_fit.rms_px, ba_fit.rms_px) + 1e-4
    check_view_geometry(views, ba_fit, min_views=8, min_tilt_range_deg=20.0)


def test_outlier_view_is_refused_by_name() -> None:
    views = synthetic_views(np.random.default_rng(4))
    bad = views[5]
    views[5] = BoardView(bad.name, bad.ids, bad.corners_px + 0.4 * np.sin(bad.ids)[:, None],
                         bad.points_b_mm)  # fmt: skip
    fit = bundle_adjust(views, NOMINAL.camera_matrix, NOMINAL.dist_coeffs)
    with pytest.raises(SensorCalibrationError, match=f"redo them.*{bad.name}") as err:
        refuse_outlier_views(fit, max_view_rms_px=0.3)
    assert err.value.views == (bad.name,)


def test_too_few_and_degenerate_views_are_errors() -> None:
    views = synthetic_views(np.random.default_rng(5))
    fit = bundle_adjust(views, NOMINAL.camera_matrix, NOMINAL.dist_coeffs)
    with pytest.raises(SensorCalibrationError, match="too few views: 4"):
        check_view_geometry(views[:4], fit, min_views=8, min_tilt_range_deg=20.0)
    # views 0, 1, 2 tilt about the image x axis only
    with pytest.raises(SensorCalibrationError, match=r"degenerate set of poses.*y axis"):
        check_view_geometry(views[:3], fit, min_views=3, min_tilt_range_deg=20.0)


def _plane_points(normal: np.ndarray, offset: float, rng: np.random.Generator, poses: int,
                  depths: np.ndarray) -> dict[str, np.ndarray]:  # fmt: skip
    """Points of a laser plane on `poses` board planes (lines in the plane) at these depths."""
    u = np.cross(normal, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(normal, u)
    base = normal * offset
    out = {}
    for k in range(poses):
        # a line in the plane: w·p = depth-dependent, running along u
        s = rng.uniform(-30, 30, 300)
        p = base + s[:, None] * u + (depths[k % len(depths)] - 200.0) * w
        out[f"v{k:02d}"] = p + 0.003 * rng.standard_normal(p.shape) * normal
    return out


def test_laser_plane_fit_recovers_the_plane_and_flags_bad_input() -> None:
    rng = np.random.default_rng(6)
    n = np.array(NOMINAL.lasers[0].normal)
    d = NOMINAL.lasers[0].offset_mm
    pts = _plane_points(n, d, rng, 6, np.array([170.0, 200.0, 240.0]))
    fit = fit_laser_plane("L1", pts, n)
    assert np.degrees(np.arccos(fit.normal @ n)) < 0.005
    assert abs(fit.offset_mm - d) < 0.002
    assert fit.rms_mm == pytest.approx(0.003, rel=0.2)
    assert fit.sigma_offset_mm < 0.002
    with pytest.raises(SensorCalibrationError, match="L1: degenerate set of poses"):
        fit_laser_plane("L1", _plane_points(n, d, rng, 6, np.array([200.0])), n)
    with pytest.raises(SensorCalibrationError, match="in 2 views, need ≥ 3"):
        fit_laser_plane("L1", dict(list(pts.items())[:2]), n)
    spoiled = dict(pts)
    spoiled["v03"] = spoiled["v03"] + 0.05 * n  # a view whose board pose is wrong
    with pytest.raises(SensorCalibrationError, match="plane fit with outliers") as err:
        fit_laser_plane("L1", spoiled, n)
    assert "v03" in err.value.views
    noisy = {k: v.copy() for k, v in pts.items()}
    noisy["v01"][::5] += 0.5 * n  # 20 % of a view's points far off
    with pytest.raises(SensorCalibrationError, match="plane fit with outliers: 60 of"):
        fit_laser_plane("L1", noisy, n)


def test_stripe_on_a_rendered_board_lies_on_the_true_plane() -> None:
    sensor = small_sensor()
    truth = SensorTruth.from_model(sensor)
    H_s_b = compose(invert(plan_views(sensor, BOARD)[3].H_b_s), from_axis_angle([0, 0, 0.02]))
    rng = np.random.default_rng(7)
    ring = render_board(truth, BOARD_TRUTH, H_s_b, rng, exposure_us=600, laser=False, ring=True)
    laser = render_board(truth, BOARD_TRUTH, H_s_b, rng, exposure_us=300, laser=True, ring=False)
    K, dist = sensor.camera_matrix, sensor.dist_coeffs
    planes = [(np.array(p.normal), p.offset_mm) for p in sensor.lasers]
    for k, along in enumerate(("rows", "columns")):
        uv = stripe_pixels(laser, ring, K, dist, H_s_b, planes, k, along)
        assert len(uv) > 40  # white squares only, clear of the other stripe
        P = pixels_on_board(uv, K, dist, H_s_b)
        off = P @ planes[k][0] - planes[k][1]
        assert abs(float(np.mean(off))) < 0.01
        assert float(np.std(off)) < 0.03


def test_record_is_plain_data_and_gives_the_sensor_model() -> None:
    rng = np.random.default_rng(8)
    lasers = []
    for p in NOMINAL.lasers:
        lasers.append({
            "name": p.name, "normal": p.normal, "offset_mm": p.offset_mm + 0.1, "rms_mm": 0.004,
            "n_points": 900, "n_outliers": 2, "sigma_angle_deg": 1e-3, "sigma_offset_mm": 1e-3,
            "spread_mm": 30.0, "view_rms_mm": {"v00": 0.004},
        })  # fmt: skip
    camera = NOMINAL.camera.model_dump() | {"fx_px": 3030.0, "cx_px": 640.0 + rng.uniform()}
    record = SensorCalibrationRecord(
        sensor=NOMINAL.name, board=BOARD.name, camera=camera, lasers=lasers,
        method="bundle_adjustment", reprojection_rms_px=0.03, view_rms_px={"v00": 0.03},
        compared=(), views=("v00",),
    )  # fmt: skip
    again = SensorCalibrationRecord.model_validate(json.loads(record.model_dump_json()))
    assert again == record
    with pytest.raises(Exception, match="frozen"):
        record.method = "opencv"  # type: ignore[misc]
    model = to_sensor_model(record, NOMINAL)
    assert model.camera.fx_px == 3030.0
    assert model.lasers[0].offset_mm == lasers[0]["offset_mm"]
    assert model.exposure == NOMINAL.exposure
    o = np.array(model.laser_sheet.origin_mm)
    for p in model.lasers:
        assert abs(np.array(p.normal) @ o - p.offset_mm) < 1e-9


def test_bundle_adjustment_estimates_the_board_bow() -> None:
    """A 3 µm bow (inside the 5 µm flatness certificate) biases a flat-board fit's focal length;
    the bundle adjustment with the bow parameter recovers both (noise-free corners)."""
    K, dist = NOMINAL.camera_matrix, NOMINAL.dist_coeffs
    rows, cols = NOMINAL.image_shape
    views = []
    for v in plan_views(NOMINAL, BOARD):
        P = BOARD.corners_b_mm.copy()
        P[:, 2] = 0.003 * bow_shape(P, BOARD.size_mm)
        H = invert(v.H_b_s)
        uv, _ = cv2.projectPoints(P, cv2.Rodrigues(H[:3, :3])[0], H[:3, 3], K, dist)
        uv = uv.reshape(-1, 2)
        inside = (uv[:, 0] > 5) & (uv[:, 0] < cols - 5) & (uv[:, 1] > 5) & (uv[:, 1] < rows - 5)
        ids = np.flatnonzero(inside)
        views.append(BoardView(v.name, ids, uv[inside], BOARD.corners_b_mm[ids]))
    flat = bundle_adjust(views, K, dist)
    bowed = bundle_adjust(views, K, dist, board_size_mm=BOARD.size_mm)
    assert abs(flat.camera_matrix[0, 0] / K[0, 0] - 1) > 3e-5  # biased by tens of ppm
    assert abs(bowed.camera_matrix[0, 0] / K[0, 0] - 1) < 1e-7
    assert bowed.bow_mm == pytest.approx(0.003, abs=1e-7)
    assert bowed.rms_px < 1e-6
