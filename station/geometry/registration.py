"""Rigid registration of point pairs (paper eq. 1-3): weighted Kabsch/Umeyama via SVD."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from station.geometry.errors import GeometryError

# A point set whose second principal extent is below this fraction of the first is collinear.
COLLINEAR_RATIO = 1e-9
# Below this extent (mm) all points coincide.
COINCIDENT_MM = 1e-9


@dataclass(frozen=True)
class Registration:
    """Result of `register_points`.

    `H_a_b` maps frame b (source points) into frame a (target points). `residuals_mm[i]` is
    |H_a_b·p_b[i] − p_a[i]|. `condition` is s1/s2 of the weighted, centred source points (the
    ratio of their largest to second principal extent): large means nearly collinear, the rotation
    about that line is then poorly determined.
    """

    H_a_b: np.ndarray
    residuals_mm: np.ndarray
    rms_mm: float
    condition: float


def _as_points(P: np.ndarray, name: str) -> np.ndarray:
    P = np.asarray(P, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3:
        raise GeometryError(f"{name}: expected an N×3 array of points, got shape {P.shape}")
    if not np.all(np.isfinite(P)):
        bad = np.flatnonzero(~np.all(np.isfinite(P), axis=1))
        raise GeometryError(f"{name}: NaN or inf in point(s) {bad.tolist()}")
    return P


def principal_extents(P: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """Singular values of the (weighted) centred points: their extents along principal axes."""
    w = np.ones(len(P)) if w is None else w
    c = (w[:, None] * P).sum(axis=0) / w.sum()
    return np.linalg.svd(np.sqrt(w)[:, None] * (P - c), compute_uv=False)


def register_points(
    P_b: np.ndarray, P_a: np.ndarray, weights: np.ndarray | None = None
) -> Registration:
    """Least-squares rigid transform H_a_b with P_a ≈ H_a_b · P_b (mm), weights ≥ 0 per pair.

    Needs ≥ 3 pairs that are not collinear. The reflection case of the SVD is guarded, so the
    result is always a proper rotation.
    """
    P_b = _as_points(P_b, "source points")
    P_a = _as_points(P_a, "target points")
    if P_a.shape != P_b.shape:
        raise GeometryError(f"point pairs: source {P_b.shape} and target {P_a.shape} differ")
    n = len(P_b)
    if n < 3:
        raise GeometryError(f"point pairs: need at least 3, got {n}")
    if weights is None:
        w = np.ones(n)
    else:
        w = np.asarray(weights, dtype=float).reshape(-1)
        if w.shape != (n,) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise GeometryError(f"weights: expected {n} finite non-negative numbers")
        if np.count_nonzero(w) < 3:
            raise GeometryError("weights: fewer than 3 pairs have a positive weight")
    for name, P in (("source points", P_b), ("target points", P_a)):
        s = principal_extents(P, w)
        if s[0] < COINCIDENT_MM:
            raise GeometryError(f"{name}: all points coincide")
        if s[1] < COLLINEAR_RATIO * s[0]:
            raise GeometryError(
                f"{name}: points are collinear (principal extents {s[0]:.3g}, {s[1]:.3g} mm)"
            )
    wn = w / w.sum()
    c_b = wn @ P_b
    c_a = wn @ P_a
    Q_b = P_b - c_b
    Q_a = P_a - c_a
    M = (wn[:, None] * Q_a).T @ Q_b  # cross-covariance, target × source
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    R = U @ D @ Vt
    H = np.eye(4)
    H[:3, :3] = R
    H[:3, 3] = c_a - R @ c_b
    residuals = np.linalg.norm(P_b @ R.T + H[:3, 3] - P_a, axis=1)
    s_b = principal_extents(P_b, w)
    return Registration(
        H_a_b=H,
        residuals_mm=residuals,
        rms_mm=float(np.sqrt(wn @ residuals**2)),
        condition=float(s_b[0] / s_b[1]),
    )
