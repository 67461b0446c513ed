"""Camera geometry of a sensor: pixels to rays, points to pixels, rays onto planes (frame S, mm).

A ray is returned as (x, y, 1): the normalised, undistorted image coordinates, so the point at
depth z on the ray is z · ray. Pixel coordinates are (col, row) with pixel centres at integers.
"""

from __future__ import annotations

import cv2
import numpy as np

from station.vision.sensor import SensorModel

# Undistortion iterates to 1e-9 of normalised coordinates (≈ 3e-6 px), not OpenCV's fixed 5 steps.
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 40, 1e-9)


def pixels_to_rays(sensor: SensorModel, uv_px: np.ndarray) -> np.ndarray:
    """Undistort N×2 pixel coordinates (col, row) into N×3 rays (x, y, 1) in S."""
    uv = np.ascontiguousarray(np.asarray(uv_px, dtype=np.float64).reshape(-1, 1, 2))
    if len(uv) == 0:
        return np.zeros((0, 3))
    xy = cv2.undistortPoints(
        uv, sensor.camera_matrix, sensor.dist_coeffs, criteria=_UNDISTORT_CRITERIA
    ).reshape(-1, 2)
    return np.column_stack([xy, np.ones(len(xy))])


def project_points(sensor: SensorModel, P_s_mm: np.ndarray) -> np.ndarray:
    """Project N×3 points in S (z > 0) to N×2 distorted pixel coordinates (col, row)."""
    P = np.ascontiguousarray(np.asarray(P_s_mm, dtype=np.float64).reshape(-1, 3))
    if np.any(P[:, 2] <= 0):
        raise ValueError("project_points: points must lie in front of the camera (z > 0 in S)")
    uv, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), sensor.camera_matrix, sensor.dist_coeffs)
    return uv.reshape(-1, 2)


def intersect_rays_plane(
    rays: np.ndarray, normal: np.ndarray, offset_mm: float
) -> tuple[np.ndarray, np.ndarray]:
    """Points (N×3, mm) where rays (x, y, 1) meet the plane normal · p = offset_mm.

    Returns (points, valid): rays nearly parallel to the plane or meeting it behind the camera
    are invalid (their points are NaN).
    """
    denom = rays @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        t = offset_mm / denom
    valid = (np.abs(denom) > 1e-6) & (t > 0)
    t = np.where(valid, t, np.nan)
    return rays * t[:, None], valid
