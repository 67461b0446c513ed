"""Intrinsics and distortion from board views: cv2.calibrateCamera and a scipy bundle adjustment.

Both minimise the same reprojection error over (fx, fy, cx, cy, k1, k2, p1, p2) and one board
pose per view; k3 is held at 0 (the lens class has no sixth-order term, and over this field of
view, r² ≤ 0.05, it would trade off against k2). The bundle adjustment starts from the nominal
sensor and per-view PnP poses, independently of OpenCV's solution, uses OpenCV's analytic
Jacobian of the projection, and gives the covariance of the intrinsics (σ² (JᵀJ)⁻¹). Given the
board's size it also estimates the board's bow (a spherical sag, one parameter): the focal length
is fixed by the perspective depth differences across tilted views, and an unmodelled bow of a
few micrometres (within a 5 µm flatness certificate) biases it by tens of ppm (3 µm: −64 ppm on
the planned views, noise-free). The one with the lower reprojection RMS is kept (the bundle
adjustment on a tie within 1e-4 px, for its covariance).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from station.sensorcal.detect import BoardView
from station.sensorcal.errors import SensorCalibrationError

N_INTRINSICS = 8  # fx, fy, cx, cy, k1, k2, p1, p2
INTRINSIC_NAMES = ("fx_px", "fy_px", "cx_px", "cy_px", "k1", "k2", "p1", "p2")
_CV_FLAGS = cv2.CALIB_FIX_K3
_CV_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)


@dataclass(frozen=True)
class IntrinsicsFit:
    """One solution: K (3×3), dist (k1, k2, p1, p2, k3), per-view poses H_s_b (b → S, mm),
    overall and per-view reprojection RMS (px), covariance of the 8 intrinsics (None if not
    computed)."""

    method: str
    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    poses: dict[str, np.ndarray]
    rms_px: float
    view_rms_px: dict[str, float]
    covariance: np.ndarray | None = None
    bow_mm: float | None = None  # estimated sag of the board centre toward the sensor


def _pose_matrix(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    H = np.eye(4)
    H[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3))[0]
    H[:3, 3] = np.asarray(tvec, dtype=float).reshape(3)
    return H


def bow_shape(points_b_mm: np.ndarray, size_mm: tuple[float, float]) -> np.ndarray:
    """dz_b/d(bow) of board points: −(1 − ρ²), ρ the distance from the pattern centre over the
    half diagonal (the centre rises toward the sensor, −z_b, by `bow`; the corners stay)."""
    w, h = size_mm
    P = np.asarray(points_b_mm)
    rho2 = ((P[:, 0] - 0.5 * w) ** 2 + (P[:, 1] - 0.5 * h) ** 2) / (0.25 * (w * w + h * h))
    return -(1.0 - rho2)


def _bowed(v: BoardView, bow_mm: float, size_mm: tuple[float, float] | None) -> np.ndarray:
    if size_mm is None or bow_mm == 0.0:
        return v.points_b_mm
    P = v.points_b_mm.copy()
    P[:, 2] += bow_mm * bow_shape(P, size_mm)
    return P


def _residuals(
    views: list[BoardView],
    K: np.ndarray,
    dist: np.ndarray,
    poses: dict[str, np.ndarray],
    bow_mm: float = 0.0,
    size_mm: tuple[float, float] | None = None,
) -> dict[str, np.ndarray]:
    out = {}
    for v in views:
        H = poses[v.name]
        rvec = cv2.Rodrigues(H[:3, :3])[0]
        uv, _ = cv2.projectPoints(_bowed(v, bow_mm, size_mm), rvec, H[:3, 3], K, dist)
        out[v.name] = uv.reshape(-1, 2) - v.corners_px
    return out


def _fit_record(
    method: str,
    views: list[BoardView],
    K: np.ndarray,
    dist: np.ndarray,
    poses: dict[str, np.ndarray],
    covariance: np.ndarray | None = None,
    bow_mm: float | None = None,
    size_mm: tuple[float, float] | None = None,
) -> IntrinsicsFit:
    res = _residuals(views, K, dist, poses, bow_mm or 0.0, size_mm)
    allr = np.concatenate(list(res.values()))
    return IntrinsicsFit(
        method=method,
        camera_matrix=K,
        dist_coeffs=dist,
        poses=poses,
        rms_px=float(np.sqrt(np.mean(np.sum(allr**2, axis=1)))),
        view_rms_px={k: float(np.sqrt(np.mean(np.sum(r**2, axis=1)))) for k, r in res.items()},
        covariance=covariance,
        bow_mm=bow_mm,
    )


def calibrate_opencv(views: list[BoardView], image_size: tuple[int, int]) -> IntrinsicsFit:
    """cv2.calibrateCamera (Zhang initialisation, LM), k3 fixed at 0; image_size (width, height)."""
    obj = [v.points_b_mm.astype(np.float32) for v in views]
    img = [v.corners_px.astype(np.float32).reshape(-1, 1, 2) for v in views]
    _, K, dist, rvecs, tvecs = cv2.calibrateCamera(
        obj, img, image_size, None, None, flags=_CV_FLAGS, criteria=_CV_CRITERIA
    )
    poses = {v.name: _pose_matrix(r, t) for v, r, t in zip(views, rvecs, tvecs, strict=True)}
    return _fit_record("opencv", views, K, dist.ravel()[:5].copy(), poses)


def bundle_adjust(
    views: list[BoardView],
    K0: np.ndarray,
    dist0: np.ndarray,
    *,
    board_size_mm: tuple[float, float] | None = None,
    loss: str = "linear",
) -> IntrinsicsFit:
    """Least squares over the 8 intrinsics, the board's bow (if `board_size_mm` is given) and 6
    pose parameters per view, from K0, dist0 and a flat board."""
    nb = N_INTRINSICS + (1 if board_size_mm is not None else 0)  # first pose parameter
    dist0 = np.r_[np.asarray(dist0, dtype=float).ravel()[:4], 0.0]
    start = [np.array([K0[0, 0], K0[1, 1], K0[0, 2], K0[1, 2], *dist0[:4]]), np.zeros(nb - 8)]
    for v in views:
        ok, rvec, tvec = cv2.solvePnP(v.points_b_mm, v.corners_px, K0, dist0)
        if not ok:
            raise SensorCalibrationError(f"view {v.name}: no board pose (solvePnP)", (v.name,))
        start.append(np.r_[rvec.ravel(), tvec.ravel()])
    x0 = np.concatenate(start)
    sizes = [len(v.ids) for v in views]
    m = 2 * sum(sizes)
    shapes = [None if board_size_mm is None else bow_shape(v.points_b_mm, board_size_mm)
              for v in views]  # fmt: skip

    def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        fx, fy, cx, cy, k1, k2, p1, p2 = x[:N_INTRINSICS]
        return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), np.array([k1, k2, p1, p2, 0])

    def project(x: np.ndarray, with_jac: bool) -> tuple[np.ndarray, np.ndarray | None]:
        K, dist = unpack(x)
        r = np.empty(m)
        J = np.zeros((m, len(x))) if with_jac else None
        row = 0
        bow = x[8] if nb > N_INTRINSICS else 0.0
        for i, v in enumerate(views):
            p = x[nb + 6 * i : nb + 6 * i + 6]
            shape = shapes[i]
            P = v.points_b_mm if shape is None else v.points_b_mm.copy()
            if shape is not None:
                P[:, 2] += bow * shape
            uv, jac = cv2.projectPoints(P, p[:3], p[3:], K, dist)
            n = 2 * len(v.ids)
            r[row : row + n] = (uv.reshape(-1, 2) - v.corners_px).ravel()
            if J is not None:
                # OpenCV's columns: rvec 3, tvec 3, fx fy 2, cx cy 2, dist (k1 k2 p1 p2 k3 ...)
                J[row : row + n, nb + 6 * i : nb + 6 * i + 6] = jac[:, :6]
                J[row : row + n, 0:4] = jac[:, 6:10]
                J[row : row + n, 4:8] = jac[:, 10:14]
                if shape is not None:  # d uv/d bow = d uv/d t · R e_z · dz/d bow
                    R = cv2.Rodrigues(p[:3])[0]
                    J[row : row + n, 8] = (jac[:, 3:6] @ R[:, 2]) * np.repeat(shape, 2)
            row += n
        return r, J

    from scipy.optimize import least_squares  # on first use: stationd starts without it

    sol = least_squares(
        lambda x: project(x, False)[0],
        x0,
        jac=lambda x: project(x, True)[1],
        method="trf" if loss != "linear" else "lm",
        loss=loss,
        x_scale="jac",
        xtol=1e-15,
        ftol=1e-15,
        gtol=1e-15,
        max_nfev=200,
    )
    K, dist = unpack(sol.x)
    r, J = project(sol.x, True)
    assert J is not None  # asked for with_jac
    dof = max(m - len(sol.x), 1)
    sigma2 = float(r @ r) / dof
    cov_all = sigma2 * np.linalg.pinv(J.T @ J)
    poses = {
        v.name: _pose_matrix(
            sol.x[nb + 6 * i : nb + 6 * i + 3], sol.x[nb + 6 * i + 3 : nb + 6 * i + 6]
        )
        for i, v in enumerate(views)
    }
    cov = cov_all[:N_INTRINSICS, :N_INTRINSICS]
    bow = float(sol.x[8]) if nb > N_INTRINSICS else None
    return _fit_record("bundle_adjustment", views, K, dist, poses, cov, bow, board_size_mm)


def refuse_outlier_views(
    fit: IntrinsicsFit, *, max_view_rms_px: float, factor: float = 3.0
) -> None:
    """SensorCalibrationError naming every view whose RMS exceeds `max_view_rms_px` or `factor`
    times the median view RMS (those views must be redone)."""
    rms = fit.view_rms_px
    limit = min(max_view_rms_px, factor * float(np.median(list(rms.values()))))
    limit = max(limit, 1e-3)
    bad = tuple(k for k, v in rms.items() if v > limit)
    if bad:
        text = ", ".join(f"{k} {rms[k]:.3f} px" for k in bad)
        raise SensorCalibrationError(
            f"views with reprojection RMS over {limit:.3f} px (redo them): {text}", bad
        )


def check_view_geometry(
    views: list[BoardView], fit: IntrinsicsFit, *, min_views: int, min_tilt_range_deg: float
) -> None:
    """Too few views, or board poses that do not tilt about both axes: SensorCalibrationError."""
    if len(views) < min_views:
        raise SensorCalibrationError(f"too few views: {len(views)}, need ≥ {min_views}")
    normals = np.array([fit.poses[v.name][:3, 2] for v in views])
    tilt_x = np.degrees(np.arctan2(normals[:, 1], normals[:, 2]))  # about the image x axis
    tilt_y = np.degrees(np.arctan2(normals[:, 0], normals[:, 2]))  # about the image y axis
    for axis, tilt in (("x", tilt_x), ("y", tilt_y)):
        spread = float(np.ptp(tilt))
        if spread < min_tilt_range_deg:
            raise SensorCalibrationError(
                f"degenerate set of poses: board tilts about the image {axis} axis span "
                f"{spread:.1f}°, need ≥ {min_tilt_range_deg:g}°"
            )
