"""Two 3D lines: closest points and their common perpendicular."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from station.geometry.errors import GeometryError

PARALLEL_DEG = 1e-6


@dataclass(frozen=True)
class LinePair:
    """Closest points c1 on line 1 and c2 on line 2 (mm); c2 − c1 is the common perpendicular."""

    c1: np.ndarray
    c2: np.ndarray
    distance_mm: float
    angle_deg: float


def _unit(d: np.ndarray, name: str) -> np.ndarray:
    d = np.asarray(d, dtype=float).reshape(-1)
    n = np.linalg.norm(d)
    if d.shape != (3,) or not np.isfinite(n) or n < 1e-15:
        raise GeometryError(f"{name}: expected a finite non-zero 3-vector, got {d.tolist()}")
    return d / n


def closest_points_of_lines(
    p1: np.ndarray, d1: np.ndarray, p2: np.ndarray, d2: np.ndarray
) -> LinePair:
    """Closest points of the lines p1 + s·d1 and p2 + t·d2 (mm); parallel lines raise."""
    u1, u2 = _unit(d1, "direction 1"), _unit(d2, "direction 2")
    p1 = np.asarray(p1, dtype=float).reshape(3)
    p2 = np.asarray(p2, dtype=float).reshape(3)
    if not (np.all(np.isfinite(p1)) and np.all(np.isfinite(p2))):
        raise GeometryError("line points: NaN or inf")
    cross = np.cross(u1, u2)
    sin_angle = np.linalg.norm(cross)
    angle_deg = float(np.degrees(np.arctan2(sin_angle, abs(u1 @ u2))))
    if angle_deg < PARALLEL_DEG:
        raise GeometryError(
            f"lines are parallel (angle {angle_deg:.3g} deg): no unique common perpendicular"
        )
    w = p1 - p2
    b = u1 @ u2
    denom = 1.0 - b * b
    s = (b * (u2 @ w) - (u1 @ w)) / denom
    t = ((u2 @ w) - b * (u1 @ w)) / denom
    c1 = p1 + s * u1
    c2 = p2 + t * u2
    return LinePair(c1=c1, c2=c2, distance_mm=float(np.linalg.norm(c2 - c1)), angle_deg=angle_deg)
