"""Least-squares shape fits with orthogonal (geometric) distances, in mm.

Each fit starts from an algebraic or SVD solution and, where that is not already the orthogonal
optimum, refines with `scipy.optimize.least_squares`. Residuals are orthogonal distances, signed
where the shape has an outside (plane: along the normal; sphere and circle: outward positive).
Degenerate input raises `GeometryError` with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from station.geometry.errors import GeometryError
from station.geometry.registration import COINCIDENT_MM, COLLINEAR_RATIO, principal_extents

# A circle from an arc shorter than this cannot be told from a line reliably.
MIN_ARC_DEG = 5.0
CIRCLE_MAX_ITERATIONS = 100  # the 2D circle's Levenberg-Marquardt (it takes 3-10)
# Coplanar within this fraction of the largest extent: too flat to fit a free-radius sphere.
COPLANAR_RATIO = 1e-6


@dataclass(frozen=True)
class PlaneFit:
    """Plane through `centroid` (mm) with unit `normal`; residuals are signed distances (mm)."""

    centroid: np.ndarray
    normal: np.ndarray
    residuals_mm: np.ndarray
    rms_mm: float


@dataclass(frozen=True)
class LineFit:
    """Line through `point` (mm, the centroid) along unit `direction`; residuals are distances."""

    point: np.ndarray
    direction: np.ndarray
    residuals_mm: np.ndarray
    rms_mm: float


@dataclass(frozen=True)
class Circle2dFit:
    """Circle in a plane: centre (2,), radius, radial residuals (same unit as the input)."""

    center: np.ndarray
    radius: float
    residuals: np.ndarray
    rms: float


@dataclass(frozen=True)
class CircleFit:
    """3D circle: centre (mm), unit normal of its plane, radius (mm), the arc the points span.

    Residuals are 3D distances from each point to the circle (signed by the radial side).
    """

    center: np.ndarray
    normal: np.ndarray
    radius_mm: float
    residuals_mm: np.ndarray
    rms_mm: float
    arc_deg: float


@dataclass(frozen=True)
class SphereFit:
    """Sphere centre (mm) and radius (mm, the given one for a known-radius fit)."""

    center: np.ndarray
    radius_mm: float
    residuals_mm: np.ndarray
    rms_mm: float


def _least_squares(*args: Any, **kwargs: Any) -> Any:
    """scipy.optimize.least_squares, imported on first use (some 45 MB with scipy.linalg)."""
    from scipy.optimize import least_squares

    return least_squares(*args, **kwargs)


def _points(P: np.ndarray, dim: int, minimum: int, what: str) -> np.ndarray:
    P = np.asarray(P, dtype=float)
    if P.ndim != 2 or P.shape[1] != dim:
        raise GeometryError(f"{what}: expected an N×{dim} array of points, got shape {P.shape}")
    if len(P) < minimum:
        raise GeometryError(f"{what}: needs at least {minimum} points, got {len(P)}")
    if not np.all(np.isfinite(P)):
        bad = np.flatnonzero(~np.all(np.isfinite(P), axis=1))
        raise GeometryError(f"{what}: NaN or inf in point(s) {bad.tolist()}")
    return P


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(r**2)))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of two 3-vectors: `np.cross`'s products and differences, without its axis
    handling (some 20 µs a call)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors u, v with (u, v, normal) right-handed and orthonormal."""
    n = normal / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = _cross(helper, n)
    u /= np.linalg.norm(u)
    return u, _cross(n, u)


def fit_plane(P: np.ndarray) -> PlaneFit:
    """Orthogonal least-squares plane (exact by SVD); ≥ 3 non-collinear points."""
    P = _points(P, 3, 3, "plane fit")
    c = P.mean(axis=0)
    _, s, Vt = np.linalg.svd(P - c, full_matrices=False)
    if s[0] < COINCIDENT_MM:
        raise GeometryError("plane fit: all points coincide")
    if s[1] < COLLINEAR_RATIO * s[0]:
        raise GeometryError("plane fit: points are collinear, the plane is undetermined")
    n = Vt[2]
    r = (P - c) @ n
    return PlaneFit(centroid=c, normal=n, residuals_mm=r, rms_mm=_rms(r))


def fit_line(P: np.ndarray) -> LineFit:
    """Orthogonal least-squares 3D line (exact by SVD); ≥ 2 distinct points."""
    P = _points(P, 3, 2, "line fit")
    c = P.mean(axis=0)
    _, s, Vt = np.linalg.svd(P - c, full_matrices=False)
    if s[0] < COINCIDENT_MM:
        raise GeometryError("line fit: all points coincide")
    d = Vt[0]
    Q = P - c
    r = np.linalg.norm(Q - np.outer(Q @ d, d), axis=1)
    return LineFit(point=c, direction=d, residuals_mm=r, rms_mm=_rms(r))


def _algebraic_hypersphere(P: np.ndarray, what: str) -> tuple[np.ndarray, float]:
    """Algebraic (Kåsa) fit |p|² + D·p + F = 0 in P's dimension: a start value for the
    geometric fit. `what` names the shape ("circle", "sphere") in the error."""
    n = P.shape[1]
    A = np.column_stack([P, np.ones(len(P))])
    b = -(P**2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    center = -0.5 * sol[:n]
    r2 = center @ center - sol[n]
    if not np.isfinite(r2) or r2 <= 0:
        raise GeometryError(f"{what} fit: points do not define a {what} (algebraic fit failed)")
    return center, float(np.sqrt(r2))


def _kasa_circle(P2: np.ndarray) -> tuple[np.ndarray, float]:
    """Algebraic circle x² + y² + D x + E y + F = 0 (start value for the geometric fit)."""
    return _algebraic_hypersphere(P2, "circle")


def arc_span_deg(angles_rad: np.ndarray) -> float:
    """Angle (deg) spanned by points at `angles_rad` around a centre: 360° minus the largest gap."""
    a = np.sort(np.mod(angles_rad, 2 * np.pi))
    gaps = np.diff(np.concatenate([a, [a[0] + 2 * np.pi]]))
    return float(np.degrees(2 * np.pi - gaps.max()))


def fit_circle_2d(P2: np.ndarray, min_arc_deg: float = MIN_ARC_DEG) -> Circle2dFit:
    """Geometric least-squares circle in 2D (≥ 3 points spanning ≥ `min_arc_deg`)."""
    P2 = _points(P2, 2, 3, "circle fit")
    c0 = P2.mean(axis=0)
    scale = float(np.abs(P2 - c0).max())
    if scale < COINCIDENT_MM:
        raise GeometryError("circle fit: all points coincide")
    Q = (P2 - c0) / scale
    _, s, _ = np.linalg.svd(Q - Q.mean(axis=0), full_matrices=False)
    if s[1] < COLLINEAR_RATIO * s[0]:
        raise GeometryError("circle fit: points are collinear (arc 0 deg), no circle")
    center, radius = _kasa_circle(Q)
    x = _refine_circle(Q, np.r_[center, radius])
    center = x[:2] * scale + c0
    radius = abs(x[2]) * scale
    d = P2 - center
    arc = arc_span_deg(np.arctan2(d[:, 1], d[:, 0]))
    if arc < min_arc_deg:
        raise GeometryError(
            f"circle fit: the points span an arc of {arc:.2f} deg, below {min_arc_deg:g} deg"
        )
    r = np.linalg.norm(d, axis=1) - radius
    return Circle2dFit(center=center, radius=radius, residuals=r, rms=_rms(r))


def _refine_circle(Q: np.ndarray, x: np.ndarray, xtol: float = 1e-15) -> np.ndarray:
    """Levenberg-Marquardt on the geometric residuals |q - c| - r of a 2D circle (x = cx, cy,
    r; Q scaled to about unit size) from the start `x`, until a step changes x by less than
    `xtol` relative: the 3-parameter normal equations in numpy (scipy's least_squares spent
    most of its ~0.3 ms a call in its own set-up; both reach the same optimum, to 1e-9 of Q's
    unit in tests/unit/test_geometry_fit.py)."""
    J = np.empty((len(Q), 3))
    J[:, 2] = -1.0

    def residuals(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d = Q - x[:2]
        rho = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
        return d, rho, rho - x[2]

    d, rho, r = residuals(x)
    cost, damping = r @ r, 1e-3
    for _ in range(CIRCLE_MAX_ITERATIONS):
        J[:, 0] = -d[:, 0] / rho
        J[:, 1] = -d[:, 1] / rho
        A, g = J.T @ J, J.T @ r
        while True:  # raise the damping until a step does not increase the cost
            step = np.linalg.solve(A + damping * np.diag(np.diag(A)), -g)
            converged = np.linalg.norm(step) <= xtol * (np.linalg.norm(x) + xtol)
            x_new = x + step
            d_new, rho_new, r_new = residuals(x_new)
            cost_new = r_new @ r_new
            if cost_new <= cost:
                x, d, rho, r, cost = x_new, d_new, rho_new, r_new, cost_new
                damping = max(0.1 * damping, 1e-12)
                break
            if converged or damping > 1e12:
                return x
            damping *= 10.0
        if converged:
            return x
    return x


def _circle_residuals(P: np.ndarray, c: np.ndarray, n: np.ndarray, radius: float) -> np.ndarray:
    """Signed 3D distances of points to the circle (centre c, unit normal n, radius)."""
    d = P - c
    h = d @ n
    rho = np.linalg.norm(d - np.outer(h, n), axis=1)
    return np.sign(rho - radius) * np.hypot(h, rho - radius)


def fit_circle_3d(P: np.ndarray, min_arc_deg: float = MIN_ARC_DEG) -> CircleFit:
    """Geometric least-squares 3D circle from a full circle or a partial arc.

    Start: plane by SVD, algebraic circle in that plane; refinement: Levenberg-Marquardt on the 3D
    point-to-circle distances over centre, normal (two angles) and radius. An arc shorter than
    `min_arc_deg` raises, naming the arc angle.
    """
    P = _points(P, 3, 3, "circle fit")
    plane = fit_plane(P)
    u, v = plane_basis(plane.normal)
    Q = P - plane.centroid
    start2 = fit_circle_2d(np.column_stack([Q @ u, Q @ v]), min_arc_deg=min_arc_deg)
    c0 = plane.centroid + start2.center[0] * u + start2.center[1] * v
    n0 = plane.normal

    def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        n = n0 + x[3] * u + x[4] * v
        return c0 + x[:3], n / np.linalg.norm(n), x[5]

    def residual(x: np.ndarray) -> np.ndarray:
        c, n, radius = unpack(x)
        d = P - c
        h = d @ n
        rho = np.linalg.norm(d - np.outer(h, n), axis=1)
        return np.concatenate([h, rho - radius])

    sol = _least_squares(residual, np.r_[0, 0, 0, 0, 0, start2.radius], method="lm", xtol=1e-15)
    c, n, radius = unpack(sol.x)
    # The centre may slide along the normal only if the fit is degenerate; keep it in the plane.
    c = c + ((plane.centroid - c) @ n) * n
    r = _circle_residuals(P, c, n, radius)
    d = P - c
    arc = arc_span_deg(np.arctan2(d @ np.cross(n, plane_basis(n)[0]), d @ plane_basis(n)[0]))
    if arc < min_arc_deg:
        raise GeometryError(
            f"circle fit: the points span an arc of {arc:.2f} deg, below {min_arc_deg:g} deg"
        )
    return CircleFit(
        center=c,
        normal=n,
        radius_mm=float(abs(radius)),
        residuals_mm=r,
        rms_mm=_rms(r),
        arc_deg=arc,
    )


def _sphere_free(P: np.ndarray) -> tuple[np.ndarray, float]:
    """Algebraic sphere |p|² + D·p + F = 0 (start value)."""
    return _algebraic_hypersphere(P, "sphere")


def _refine_sphere(
    P: np.ndarray, center: np.ndarray, radius: float | None, fixed_radius: bool
) -> tuple[np.ndarray, float]:
    def residual(x: np.ndarray) -> np.ndarray:
        r = radius if fixed_radius else x[3]
        return np.linalg.norm(P - x[:3], axis=1) - r

    def jac(x: np.ndarray) -> np.ndarray:
        d = P - x[:3]
        g = -d / np.linalg.norm(d, axis=1)[:, None]
        return g if fixed_radius else np.column_stack([g, -np.ones(len(P))])

    x0 = center if fixed_radius else np.r_[center, radius]
    sol = _least_squares(residual, x0, jac=jac, method="lm", xtol=1e-15)
    return sol.x[:3], float(radius if fixed_radius else abs(sol.x[3]))  # type: ignore[arg-type]  # radius given when fixed


def fit_sphere(
    P: np.ndarray, radius_mm: float | None = None, center_guess: np.ndarray | None = None
) -> SphereFit:
    """Geometric least-squares sphere; free radius (≥ 4 non-coplanar points) or known radius.

    With a known radius, 3 points suffice and the points may lie on one circle (a laser stripe on
    a sphere): the centre is then on the circle's axis at ±√(R² − ρ²), a two-fold choice that
    `center_guess` (mm, same frame) resolves by proximity; without a guess it raises.
    """
    if radius_mm is None:
        P = _points(P, 3, 4, "sphere fit")
        s = principal_extents(P)
        if s[0] < COINCIDENT_MM:
            raise GeometryError("sphere fit: all points coincide")
        if s[2] < COPLANAR_RATIO * s[0]:
            raise GeometryError("sphere fit: points are coplanar; a free radius is undetermined")
        center, radius = _sphere_free(P)
        center, radius = _refine_sphere(P, center, radius, fixed_radius=False)
    else:
        if not (np.isfinite(radius_mm) and radius_mm > 0):
            raise GeometryError(f"sphere fit: radius_mm must be positive, got {radius_mm!r}")
        P = _points(P, 3, 3, "sphere fit")
        s = principal_extents(P)
        if s[0] < COINCIDENT_MM or s[1] < COLLINEAR_RATIO * s[0]:
            raise GeometryError("sphere fit: points are coincident or collinear")
        if center_guess is None and s[2] < 1e-3 * s[0]:
            raise GeometryError(
                "sphere fit: points lie on one circle; the centre has two solutions, "
                "give center_guess to choose"
            )
        if center_guess is not None:
            starts = _known_radius_starts(P, radius_mm)
            g = np.asarray(center_guess, dtype=float).reshape(3)
            start = min(starts, key=lambda c: float(np.linalg.norm(c - g)))
        else:
            start, _ = _sphere_free(P)
        center, radius = _refine_sphere(P, start, radius_mm, fixed_radius=True)
    r = np.linalg.norm(P - center, axis=1) - radius
    return SphereFit(center=center, radius_mm=radius, residuals_mm=r, rms_mm=_rms(r))


def _known_radius_starts(P: np.ndarray, radius_mm: float) -> list[np.ndarray]:
    """The two candidate centres of a known-radius sphere through points near one circle."""
    plane = fit_plane(P)
    u, v = plane_basis(plane.normal)
    Q = P - plane.centroid
    c2, rho = _kasa_circle(np.column_stack([Q @ u, Q @ v]))
    c = plane.centroid + c2[0] * u + c2[1] * v
    h = np.sqrt(max(radius_mm**2 - rho**2, 0.0))
    return [c + h * plane.normal, c - h * plane.normal]
