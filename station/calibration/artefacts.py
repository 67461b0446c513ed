"""Arm-probed artefacts: sphere centres and key frames from probe-centre points (frame A, mm).

A portable arm reports probe-*centre* points: the ball centre, one probe radius away from the
touched surface along its outward normal. Every function here compensates that radius.

Key frame K (the key/pin interface of the connecting rod, the sensor and the target):
- z: normal of the mating face, pointing out of the part (away from the material). Probe centres
  on the face lie on a plane one probe radius above it; the face is that plane moved back by the
  radius. The sign is fixed by the pin hole, which goes into the material (z < 0).
- origin: the pin-hole axis where it meets the face. The hole's probe centres lie on a cylinder
  coaxial with the hole; with the axis along z (the hole is drilled square to the face), their
  projections onto the face form a circle whose centre is the origin.
- x: along the keyway, from the pin hole toward the slot. The two side walls are probed as two
  runs; projected onto the face, each run lies on a line parallel to the slot, so the principal
  direction of both runs, each centred on its own mean, is x (exact for parallel walls).
- y = z × x.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from station.calibration.errors import CalibrationError
from station.geometry import (
    GeometryError,
    fit_circle_2d,
    fit_plane,
    fit_sphere,
    make_transform,
    plane_basis,
)

# An arm sphere fit whose RMS residual exceeds this is a bad probe run (a slip, dirt).
SPHERE_RMS_LIMIT_MM = 0.05
# Keyway probe points must spread at least this far along the slot to give the x direction.
KEYWAY_MIN_SPAN_MM = 5.0


@dataclass(frozen=True)
class ProbedSphere:
    """Centre (A, mm) of a probed sphere and the fit's quality."""

    centre_mm: np.ndarray
    radius_mm: float
    rms_mm: float
    points: int


@dataclass(frozen=True)
class KeyFrame:
    """H_a_k from probing a key interface, with the figures that say how well it is defined."""

    H_a_k: np.ndarray
    face_rms_mm: float
    pin_rms_mm: float
    pin_radius_mm: float
    keyway_span_mm: float
    keyway_rms_mm: float
    x_uncertainty_deg: float


def probed_sphere(
    points_a: np.ndarray,
    probe_radius_mm: float,
    sphere_radius_mm: float | None = None,
    name: str = "sphere",
    rms_limit_mm: float = SPHERE_RMS_LIMIT_MM,
) -> ProbedSphere:
    """Centre of a sphere from probe-centre points on it (the probe touched it from outside).

    With a known (calibrated) sphere radius the fit holds radius + probe radius fixed, which pins
    the centre on a partial cap; without it the radius is fitted too.
    """
    P = np.asarray(points_a, float)
    try:
        if sphere_radius_mm is None:
            fit = fit_sphere(P)
            radius = fit.radius_mm - probe_radius_mm
        else:
            fit = fit_sphere(P, radius_mm=sphere_radius_mm + probe_radius_mm)
            radius = sphere_radius_mm
    except GeometryError as exc:
        raise CalibrationError(f"{name}: {exc}") from None
    if fit.rms_mm > rms_limit_mm:
        raise CalibrationError(
            f"{name}: probe points fit the sphere with RMS {fit.rms_mm:.4f} mm, over the limit "
            f"{rms_limit_mm:.4f} mm; probe it again"
        )
    return ProbedSphere(centre_mm=fit.center, radius_mm=radius, rms_mm=fit.rms_mm, points=len(P))


def key_frame(
    face_a: np.ndarray,
    pin_a: np.ndarray,
    keyway_left_a: np.ndarray,
    keyway_right_a: np.ndarray,
    probe_radius_mm: float,
    name: str = "key",
    max_x_uncertainty_deg: float = 0.2,
) -> KeyFrame:
    """H_a_k of a key interface from probe-centre points on its face, pin hole and keyway walls.

    See the module docstring for the construction. Raises CalibrationError when a surface is
    degenerate or the keyway direction is too poorly defined (an ill-conditioned key frame).
    """
    try:
        face = fit_plane(np.asarray(face_a, float))
    except GeometryError as exc:
        raise CalibrationError(f"{name}: face: {exc}") from None
    n = face.normal
    pin = np.asarray(pin_a, float)
    if np.mean((pin - face.centroid) @ n) > 0:
        n = -n  # the pin hole goes into the material: it must lie below the face
    face_point = face.centroid - probe_radius_mm * n
    u, v = plane_basis(n)

    def in_face(P: np.ndarray) -> np.ndarray:
        Q = np.asarray(P, float) - face_point
        return np.column_stack([Q @ u, Q @ v])

    try:
        circle = fit_circle_2d(in_face(pin), min_arc_deg=90.0)
    except GeometryError as exc:
        raise CalibrationError(f"{name}: pin hole: {exc}") from None
    origin = face_point + circle.center[0] * u + circle.center[1] * v
    walls = [in_face(w) - circle.center for w in (keyway_left_a, keyway_right_a)]
    for side, wall in zip(("left", "right"), walls, strict=True):
        if len(wall) < 2:
            raise CalibrationError(f"{name}: keyway {side} wall: needs at least 2 points")
    centred = np.vstack([w - w.mean(axis=0) for w in walls])
    x2 = np.linalg.svd(centred, full_matrices=False)[2][0]
    if x2 @ np.vstack(walls).mean(axis=0) < 0:
        x2 = -x2  # from the pin hole toward the slot
    along = centred @ x2
    across = centred @ np.array([-x2[1], x2[0]])
    span = float(np.ptp(np.vstack(walls) @ x2))
    dof = max(len(centred) - 3, 1)
    wall_rms = float(np.sqrt(np.sum(across**2) / dof))
    # 1σ of the common direction of two parallel line fits: σ_across / √(Σ along²)
    # (no spread along the slot within a wall: no direction at all)
    along_norm = float(np.sqrt(np.sum(along**2)))
    x_unc = float(np.degrees(wall_rms / along_norm)) if along_norm > 1e-9 else float("inf")
    if span < KEYWAY_MIN_SPAN_MM or x_unc > max_x_uncertainty_deg:
        raise CalibrationError(
            f"{name}: keyway: points span {span:.2f} mm along the slot (min "
            f"{KEYWAY_MIN_SPAN_MM:g}) and give the x axis to ±{x_unc:.3f}° (limit "
            f"{max_x_uncertainty_deg:g}°): ill-conditioned key frame, probe along the slot"
        )
    x = x2[0] * u + x2[1] * v
    R = np.column_stack([x, np.cross(n, x), n])
    return KeyFrame(
        H_a_k=make_transform(R, origin),
        face_rms_mm=face.rms_mm,
        pin_rms_mm=circle.rms,
        pin_radius_mm=circle.radius + probe_radius_mm,
        keyway_span_mm=span,
        keyway_rms_mm=wall_rms,
        x_uncertainty_deg=x_unc,
    )


def smallest_triangle_angle_deg(centres: np.ndarray) -> float:
    """Smallest interior angle (deg) of the triangle of three points."""
    P = np.asarray(centres, float).reshape(3, 3)
    angles = []
    for i in range(3):
        a, b = P[(i + 1) % 3] - P[i], P[(i + 2) % 3] - P[i]
        na, nb = np.linalg.norm(a), np.linalg.norm(b)
        if na < 1e-9 or nb < 1e-9:
            return 0.0
        angles.append(np.degrees(np.arccos(np.clip(a @ b / (na * nb), -1.0, 1.0))))
    return float(min(angles))


def check_sphere_triangle(centres: np.ndarray, name: str, min_angle_deg: float = 15.0) -> float:
    """The three sphere centres must make a proper triangle; returns its smallest angle (deg)."""
    angle = smallest_triangle_angle_deg(centres)
    if angle < min_angle_deg:
        raise CalibrationError(
            f"{name}: the three spheres are nearly collinear (smallest triangle angle "
            f"{angle:.2f}°, limit {min_angle_deg:g}°); the rotation about their line is undefined"
        )
    return angle
