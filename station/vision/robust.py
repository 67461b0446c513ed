"""Robust plane from stripe points: RANSAC for the dominant plane, least squares on its inliers.

Stripe points off the surface (the laser through a hole onto what lies behind, stray reflections)
are a minority that least squares alone would follow; the dominant plane does not.
"""

from __future__ import annotations

import numpy as np

from station.geometry import PlaneFit, fit_plane

_TRIALS = 64
_VOTERS = 500  # the trials are scored on this many points
_SEED = 20240613  # fixed: the same image always gives the same measurement


def robust_plane(P_mm: np.ndarray, inlier_mm: float) -> tuple[PlaneFit, np.ndarray]:
    """Plane through the most points within `inlier_mm`, refined by least squares.

    Returns (fit on the inliers, boolean inlier mask over P). Raises GeometryError (from
    fit_plane) when the inliers are collinear or too few.
    """
    P = np.asarray(P_mm, dtype=float)
    if len(P) < 3:
        return fit_plane(P), np.ones(len(P), dtype=bool)
    rng = np.random.default_rng(_SEED)
    idx = rng.integers(0, len(P), size=(_TRIALS, 3))
    a, b, c = P[idx[:, 0]], P[idx[:, 1]], P[idx[:, 2]]
    e, f = b - a, c - a
    # e × f by components (np.cross's own arithmetic, without its axis handling)
    n = np.column_stack(
        [
            e[:, 1] * f[:, 2] - e[:, 2] * f[:, 1],
            e[:, 2] * f[:, 0] - e[:, 0] * f[:, 2],
            e[:, 0] * f[:, 1] - e[:, 1] * f[:, 0],
        ]
    )
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-9
    n = n[ok] / norm[ok, None]
    d = np.einsum("ij,ij->i", n, a[ok])
    if len(n):
        votes = P[rng.choice(len(P), size=min(len(P), _VOTERS), replace=False)]
        counts = (np.abs(votes @ n.T - d) < inlier_mm).sum(axis=0)
        best = int(np.argmax(counts))
        inliers = np.abs(P @ n[best] - d[best]) < inlier_mm
    else:
        inliers = np.ones(len(P), dtype=bool)
    for _ in range(2):  # least squares on the inliers, then re-select once against that plane
        fit = fit_plane(P[inliers])
        selected = np.abs((P - fit.centroid) @ fit.normal) < inlier_mm
        if np.array_equal(selected, inliers):
            return fit, inliers  # the same points again: every later fit would be this one
        inliers = selected
    return fit_plane(P[inliers]), inliers
