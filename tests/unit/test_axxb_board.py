"""AX=XB from board views: the PnP board pose and our own reprojection refinement."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from station.calibration.axxb import solve_axxb
from station.calibration.axxb_board import board_pose, refine_handeye
from station.calibration.errors import CalibrationError
from station.geometry import compose, from_axis_angle, invert, pose_difference, to_axis_angle
from station.sensorcal.board import load_board
from station.sensorcal.detect import BoardView
from station.vision.sensor import load_sensor_model

ROOT = Path(__file__).resolve().parents[2]
BOARD = load_board(ROOT / "config/boards.toml")
SENSOR = load_sensor_model(ROOT / "config/sensors/line_cross_v1.toml")
K, DIST = SENSOR.camera_matrix, SENSOR.dist_coeffs
H_F_S = from_axis_angle([0.2, -0.1, 1.5], [12.0, -60.0, 150.0])
H_B_BOARD = from_axis_angle([3.0, 0.1, -0.2], [1400.0, 300.0, -200.0])


def views(n: int, rng: np.random.Generator, sigma_px: float):
    """Board views tilted up to 30° at 180-220 mm; flange poses H_b_f = Y·inv(H_s_board)·inv(X)."""
    centre = np.array([0.5 * BOARD.size_mm[0], 0.5 * BOARD.size_mm[1], 0.0])
    H_b_f, out, truth = [], [], []
    for j in range(n):
        axis = rng.normal(size=3)
        tilt = from_axis_angle(axis / np.linalg.norm(axis) * np.radians(rng.uniform(10, 30)))
        H = compose(
            from_axis_angle([0, 0, 0], [*rng.normal(0, 3.0, 2), rng.uniform(180, 220)]),
            tilt,
            from_axis_angle([0, 0, 0], -centre),
        )
        P = BOARD.corners_b_mm
        rvec, tvec = to_axis_angle(H)
        uv = cv2.projectPoints(P, rvec, tvec, K, DIST)[0].reshape(-1, 2)
        ids = np.arange(len(P))
        out.append(BoardView(f"v{j}", ids, uv + rng.normal(0, sigma_px, uv.shape), P))
        truth.append(H)
        H_b_f.append(compose(H_B_BOARD, invert(H), invert(H_F_S)))
    return H_b_f, out, truth


def test_board_pose_recovers_the_true_pose() -> None:
    _, vs, truth = views(3, np.random.default_rng(0), 0.0)
    for v, H in zip(vs, truth, strict=True):
        dt, dr = pose_difference(board_pose(v, K, DIST), H)
        assert dt < 1e-6
        assert dr < 1e-6


def test_refinement_recovers_hand_eye_from_noisy_corners() -> None:
    A, vs, _ = views(12, np.random.default_rng(1), 0.05)
    solutions, _ = solve_axxb(A, [board_pose(v, K, DIST) for v in vs])
    tsai = next(s for s in solutions if s.method == "tsai")
    assert tsai.H_f_s is not None
    start = compose(tsai.H_f_s, from_axis_angle([0.01, 0, 0], [0.5, -0.5, 0.5]))  # a worse start
    fit = refine_handeye(A, vs, K, DIST, start)
    dt, dr = pose_difference(fit.H_f_s, H_F_S)
    assert dt < 0.05
    assert dr < 0.01
    assert pose_difference(fit.H_b_board, H_B_BOARD)[0] < 0.05
    assert 0.03 < fit.rms_px < 0.08  # the noise drawn (0.05 px per axis → 0.07 px per corner)
    assert fit.corners == 12 * len(BOARD.corners_b_mm)


def test_refinement_sees_a_wrong_flange_pose() -> None:
    A, vs, _ = views(8, np.random.default_rng(2), 0.0)
    A[3] = compose(A[3], from_axis_angle([0, 0, 0], [0.0, 2.0, 0.0]))  # a 2 mm wrong pose
    fit = refine_handeye(A, vs, K, DIST, H_F_S)
    assert fit.view_rms_max_px > 5 * fit.rms_px / np.sqrt(8)


def test_bad_input_is_refused() -> None:
    A, vs, _ = views(3, np.random.default_rng(3), 0.0)
    with pytest.raises(CalibrationError, match="as many board views"):
        refine_handeye(A[:2], vs, K, DIST, H_F_S)
    few = BoardView("v9", vs[0].ids[:3], vs[0].corners_px[:3], vs[0].points_b_mm[:3])
    with pytest.raises(CalibrationError, match="view v9: 3 corners"):
        board_pose(few, K, DIST)
    A[0] = np.full((4, 4), np.nan)
    with pytest.raises(CalibrationError, match="NaN"):
        refine_handeye(A, vs, K, DIST, H_F_S)
