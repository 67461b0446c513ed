"""AX=XB from calibration-board views: board poses in S, and our own reprojection refinement.

Data: K robot poses with the board fixed on its bench; at each, the flange pose from a model and
the joints read (H_b_f(j)) and the board's ChArUco corners detected in the ring-light image
(station/sensorcal/detect.py). The camera frame is S (station/vision/sensor.py), so with the
sensor's calibrated K and distortion each view's board pose H_s_board(j) comes from PnP, and
the OpenCV methods of station/calibration/axxb.py take (H_b_f, H_s_board) as they take
(H_b_f, H_s_g).

Our own method (`refine_handeye`): least squares over the hand-eye X = H_f_s and the board in
the base Y = H_b_board (6 + 6 parameters, as increments right-multiplied on a start), the
residuals the reprojection errors (px) of every detected corner of every view through

    H_s_board(j) = inv(X) · inv(H_b_f(j)) · Y,

so the image measurements are weighted as the camera made them (a far view's pose is not
trusted as much as a near one's, which AX=XB on poses cannot know). It starts from an OpenCV
solution and Y from the mean of H_b_f(j) · X · H_s_board(j).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares

from station.calibration.errors import CalibrationError
from station.calibration.handeye import mean_transform
from station.geometry import from_axis_angle, invert, to_axis_angle
from station.sensorcal.detect import BoardView


def board_pose(view: BoardView, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """H_s_board (board → S, mm) of one view's corners through the camera (K 3×3, dist OpenCV's
    (k1, k2, p1, p2, k3)); CalibrationError naming the view if PnP fails."""
    if len(view.ids) < 4:
        raise CalibrationError(f"view {view.name}: {len(view.ids)} corners, PnP needs ≥ 4")
    ok, rvec, tvec = cv2.solvePnP(
        view.points_b_mm, view.corners_px, K, dist, flags=cv2.SOLVEPNP_ITERATIVE
    )
    if not ok:
        raise CalibrationError(f"view {view.name}: no board pose (solvePnP)")
    rvec, tvec = cv2.solvePnPRefineLM(view.points_b_mm, view.corners_px, K, dist, rvec, tvec)
    return from_axis_angle(rvec.ravel(), tvec.ravel())


@dataclass(frozen=True)
class RefinedHandEye:
    """Our own solution: H_f_s, H_b_board (mm), corner reprojection RMS and the largest view's
    RMS (px), corners used."""

    H_f_s: np.ndarray
    H_b_board: np.ndarray
    rms_px: float
    view_rms_max_px: float
    corners: int


def _project(H_s_board: np.ndarray, P: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    rvec, tvec = to_axis_angle(H_s_board)
    return cv2.projectPoints(P, rvec, tvec, K, dist)[0].reshape(-1, 2)


def refine_handeye(
    H_b_f: Sequence[np.ndarray],
    views: Sequence[BoardView],
    K: np.ndarray,
    dist: np.ndarray,
    H_f_s0: np.ndarray,
) -> RefinedHandEye:
    """Hand-eye and board pose minimising the corner reprojection error over every view (see the
    module docstring), from the start `H_f_s0`; views in the order of `H_b_f`."""
    A = np.asarray(H_b_f, dtype=float)
    if A.ndim != 3 or A.shape[1:] != (4, 4) or len(A) != len(views) or len(A) < 3:
        raise CalibrationError(
            f"hand-eye refinement: expected ≥ 3 flange poses and as many board views, got "
            f"{A.shape} and {len(views)}"
        )
    if not np.all(np.isfinite(A)):
        raise CalibrationError("hand-eye refinement: NaN or inf in the flange poses")
    X0 = np.asarray(H_f_s0, dtype=float)
    Y0 = mean_transform([a @ X0 @ board_pose(v, K, dist) for a, v in zip(A, views, strict=True)])
    inv_A = [invert(a) for a in A]

    def poses(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return X0 @ from_axis_angle(x[:3], x[3:6]), Y0 @ from_axis_angle(x[6:9], x[9:12])

    def residuals(x: np.ndarray) -> np.ndarray:
        X, Y = poses(x)
        inv_X = invert(X)
        return np.concatenate(
            [
                (_project(inv_X @ ia @ Y, v.points_b_mm, K, dist) - v.corners_px).ravel()
                for ia, v in zip(inv_A, views, strict=True)
            ]
        )

    fit = least_squares(residuals, np.zeros(12), x_scale="jac", xtol=1e-12, ftol=1e-12)
    X, Y = poses(fit.x)
    r = fit.fun.reshape(-1, 2)
    sizes = np.cumsum([len(v.ids) for v in views])[:-1]
    per_view = [float(np.sqrt(np.mean(np.sum(e**2, axis=1)))) for e in np.split(r, sizes)]
    return RefinedHandEye(
        H_f_s=X,
        H_b_board=Y,
        rms_px=float(np.sqrt(np.mean(np.sum(r**2, axis=1)))),
        view_rms_max_px=max(per_view),
        corners=len(r),
    )
