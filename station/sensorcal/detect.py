"""ChArUco corners of one ring-light image (pixels, col/row, centres at integers).

OpenCV's CharucoDetector finds the markers and the corners between them; each corner is then
refined by cornerSubPix on the image flattened and smoothed. Flattened: the ring light's falloff
over a tilted board (cos · 1/distance²: a few 0.1 % per pixel) shifts a blurred corner toward
the brighter side, a bias that grows with the tilt and so went into the focal length (+40 ppm,
2σ, over 60 views of the realistic world's r1); dividing by the white and black envelopes of the
print removes it (+8 ppm, docs/RESULTS.md). Smoothed by a Gaussian of `smooth_px`: on the raw
image of a sharp lens (edges about a pixel wide) the gradient fit locks toward pixel positions by
up to ±0.05 px; smoothing first removes most of that (measured on rendered boards: mean corner error
0.053 px raw, 0.014 px after a 2.5 px smoothing, docs/RESULTS.md). The refinement window stays
inside the white gap between a corner and its markers.

ChArUco finds a corner only where both its neighbouring markers are seen whole, so about a third
of the corners in the image (those by the image border, where the distortion is largest and the
principal point is seen best) are missed. Given a camera model (the nominal one does), the other
corners are predicted from the board pose of the found ones (solvePnP, then projection) and
refined the same way; one is kept when its refinement window lies inside the image, it moves by
less than `max_shift_px` from the prediction and the smoothed image is a saddle there (the
Hessian's determinant negative: a chessboard corner, not an edge or a marker).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from station.sensorcal.board import CharucoSection, cv_board
from station.sensorcal.errors import SensorCalibrationError

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-6)


@dataclass(frozen=True)
class BoardView:
    """Corners found in one view: ids (N,), pixels (N, 2), board points (N, 3) mm in b."""

    name: str
    ids: np.ndarray
    corners_px: np.ndarray
    points_b_mm: np.ndarray


def detect_board(
    image: np.ndarray,
    board: CharucoSection,
    view: str,
    *,
    min_corners: int = 20,
    smooth_px: float = 2.5,
    max_window_px: int = 11,
    camera: tuple[np.ndarray, np.ndarray] | None = None,
    max_shift_px: float = 2.0,
    flatten: bool = True,
) -> BoardView:
    """The board's corners in `image` (uint8 H×W); with `camera` (K, dist: a model within a few
    pixels of the true one) also the predicted corners ChArUco missed (module docstring).
    SensorCalibrationError names the view when fewer than `min_corners` are found."""
    if image.ndim != 2 or image.dtype != np.uint8:
        raise SensorCalibrationError(
            f"view {view}: expected a mono8 image, got {image.dtype} {image.shape}", (view,)
        )
    detector = cv2.aruco.CharucoDetector(cv_board(board))
    corners, ids, _, _ = detector.detectBoard(image)
    n = 0 if ids is None else len(ids)
    if n < min_corners:
        raise SensorCalibrationError(
            f"view {view}: board not found ({n} ChArUco corners, need ≥ {min_corners})", (view,)
        )
    ids = ids.ravel().astype(int)
    uv = corners.reshape(-1, 2).astype(np.float32)
    half = _window(board, ids, uv, max_window_px)
    flat = _flatten(image, board, uv) if flatten else image.astype(np.float32)
    smooth = cv2.GaussianBlur(flat, (0, 0), smooth_px)
    refined = cv2.cornerSubPix(smooth, uv.copy(), (half, half), (-1, -1), _SUBPIX_CRITERIA)
    corners_px = refined.reshape(-1, 2).astype(float)
    if camera is not None:
        more, more_px = _missed_corners(smooth, board, ids, corners_px, camera, half, max_shift_px)
        ids, corners_px = np.r_[ids, more], np.vstack([corners_px, more_px])
    order = np.argsort(ids)
    return BoardView(
        name=view,
        ids=ids[order],
        corners_px=corners_px[order],
        points_b_mm=board.corners_b_mm[ids[order]],
    )


def _missed_corners(
    smooth: np.ndarray,
    board: CharucoSection,
    ids: np.ndarray,
    corners_px: np.ndarray,
    camera: tuple[np.ndarray, np.ndarray],
    half: int,
    max_shift_px: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Ids and refined pixels of the corners not in `ids`, predicted by the board's pose."""
    K, dist = camera
    P = board.corners_b_mm
    ok, rvec, tvec = cv2.solvePnP(P[ids], corners_px, K, dist)
    missing = np.setdiff1d(np.arange(len(P)), ids)
    if not ok or len(missing) == 0:
        return np.zeros(0, dtype=int), np.zeros((0, 2))
    depth = (cv2.Rodrigues(rvec)[0] @ P[missing].T + tvec).T[:, 2]
    uv, _ = cv2.projectPoints(P[missing], rvec, tvec, K, dist)
    uv = uv.reshape(-1, 2)
    rows, cols = smooth.shape
    edge = half + 3
    inside = (depth > 0) & (uv[:, 0] >= edge) & (uv[:, 0] <= cols - 1 - edge)
    inside &= (uv[:, 1] >= edge) & (uv[:, 1] <= rows - 1 - edge)
    missing, uv = missing[inside], uv[inside]
    if len(missing) == 0:
        return np.zeros(0, dtype=int), np.zeros((0, 2))
    start = uv.astype(np.float32).reshape(-1, 1, 2)
    got = cv2.cornerSubPix(smooth, start.copy(), (half, half), (-1, -1), _SUBPIX_CRITERIA)
    got = got.reshape(-1, 2).astype(float)
    inside = (got[:, 0] >= edge) & (got[:, 0] <= cols - 1 - edge)
    inside &= (got[:, 1] >= edge) & (got[:, 1] <= rows - 1 - edge)
    keep = inside & (np.linalg.norm(got - uv, axis=1) < max_shift_px)
    keep[keep] = _saddle(smooth, got[keep])
    return missing[keep], got[keep]


def _saddle(img: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Whether the image is a saddle at each pixel (Hessian determinant < 0, central
    differences at the nearest pixel)."""
    c = np.rint(uv[:, 0]).astype(int)
    r = np.rint(uv[:, 1]).astype(int)
    dxx = img[r, c + 1] - 2 * img[r, c] + img[r, c - 1]
    dyy = img[r + 1, c] - 2 * img[r, c] + img[r - 1, c]
    dxy = 0.25 * (img[r + 1, c + 1] - img[r + 1, c - 1] - img[r - 1, c + 1] + img[r - 1, c - 1])
    return np.asarray(dxx * dyy - dxy * dxy < 0)


def _window(board: CharucoSection, ids: np.ndarray, uv: np.ndarray, max_px: int) -> int:
    """Half window (px) that stays 30 % inside the corner-to-marker gap at this view's scale."""
    P = board.corners_b_mm[ids, :2]
    d_mm = np.linalg.norm(P[:, None] - P[None], axis=2)
    d_px = np.linalg.norm(uv[:, None] - uv[None], axis=2)
    near = (d_mm > 0) & (d_mm < 1.01 * board.square_mm)
    px_per_mm = float(np.min(d_px[near] / d_mm[near])) if near.any() else 1.0
    gap_px = 0.5 * (board.square_mm - board.marker_mm) * px_per_mm
    return int(np.clip(np.floor(0.7 * gap_px), 3, max_px))


def _flatten(image: np.ndarray, board: CharucoSection, uv: np.ndarray) -> np.ndarray:
    """The image with the lighting divided out: (I − black) / (white − black), the envelopes
    of the black and the white print (min and max over about a square, then smoothed)."""
    d = np.linalg.norm(uv[:, None] - uv[None], axis=2)
    square_px = float(np.median(np.sort(d, axis=1)[:, 1])) if len(uv) > 1 else 50.0
    k = max(int(1.5 * square_px) | 1, 3)
    img = image.astype(np.float32)
    kernel = np.ones((k, k), np.uint8)
    hi = cv2.GaussianBlur(cv2.dilate(img, kernel), (0, 0), 0.5 * square_px)
    lo = cv2.GaussianBlur(cv2.erode(img, kernel), (0, 0), 0.5 * square_px)
    flat: np.ndarray = (img - lo) / np.maximum(hi - lo, np.float32(1.0))
    return flat
