"""Shape fits: exact shapes, noise consistent with σ/√N, rigid-motion invariance, degeneracy."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from station.geometry import (
    GeometryError,
    closest_points_of_lines,
    fit_circle_2d,
    fit_circle_3d,
    fit_line,
    fit_plane,
    fit_sphere,
    from_axis_angle,
    plane_basis,
    transform_points,
    transform_vectors,
)

RNG = np.random.default_rng(2024)


def circle_points(c, n, r, arc_deg, k, rng=RNG):
    u, v = plane_basis(np.asarray(n, float))
    # evenly spread with jitter, so the spanned arc is close to arc_deg
    t = np.linspace(0, np.radians(arc_deg), k, endpoint=arc_deg < 360)
    t += rng.uniform(-0.2, 0.2, k) * np.radians(arc_deg) / k
    return c + r * (np.outer(np.cos(t), u) + np.outer(np.sin(t), v))


def sphere_points(c, r, k, rng=RNG, cap=None):
    d = rng.normal(size=(k, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    if cap is not None:
        d = d[d[:, 2] > np.cos(np.radians(cap))]
    return c + r * d


def test_plane_exact_and_signed_residuals():
    u, v = plane_basis(np.array([1.0, 2.0, 2.0]) / 3)
    P = 10 + RNG.uniform(-50, 50, (30, 1)) * u + RNG.uniform(-50, 50, (30, 1)) * v
    fit = fit_plane(P)
    assert abs(abs(fit.normal @ [1 / 3, 2 / 3, 2 / 3]) - 1) < 1e-12
    assert fit.rms_mm < 1e-12
    off = fit_plane(np.vstack([P, P[0] + 3 * fit.normal]))
    assert off.residuals_mm[-1] > 0


def test_line_exact():
    d = np.array([0.0, 0.6, 0.8])
    P = np.array([1.0, 2.0, 3.0]) + np.outer(np.linspace(-100, 100, 7), d)
    fit = fit_line(P)
    assert abs(abs(fit.direction @ d) - 1) < 1e-12
    assert fit.rms_mm < 1e-12


@pytest.mark.parametrize("arc", [360.0, 90.0, 30.0])
def test_circle_exact_full_and_partial_arcs(arc):
    c, n, r = np.array([100.0, -50.0, 20.0]), np.array([0.2, 0.3, 0.93]), 37.0
    fit = fit_circle_3d(circle_points(c, n / np.linalg.norm(n), r, arc, 40))
    np.testing.assert_allclose(fit.center, c, atol=1e-8)
    assert fit.radius_mm == pytest.approx(r, abs=1e-8)
    assert fit.arc_deg == pytest.approx(arc, abs=2 * arc / 40)  # the span misses one gap


def test_circle_noise_consistent_with_sigma():
    sigma, n_pts, trials = 0.01, 200, 40
    c, n, r = np.zeros(3), np.array([0.0, 0.0, 1.0]), 25.0
    errs = []
    for _ in range(trials):
        P = circle_points(c, n, r, 360, n_pts) + RNG.normal(0, sigma, (n_pts, 3))
        errs.append(fit_circle_3d(P).center - c)
    # in-plane centre σ ≈ σ·√(2/N) for a full circle; allow 2× for the normal's contribution
    rms = np.sqrt(np.mean(np.square(errs)[:, :2]))
    assert rms < 2 * sigma * np.sqrt(2 / n_pts)


def test_circle_2d_exact():
    t = np.linspace(0, 2, 12)
    P = np.column_stack([3 + 5 * np.cos(t), -1 + 5 * np.sin(t)])
    fit = fit_circle_2d(P)
    np.testing.assert_allclose(fit.center, [3, -1], atol=1e-10)
    assert fit.radius == pytest.approx(5.0)


def test_circle_2d_reaches_scipys_optimum():
    """The numpy Levenberg-Marquardt of fit_circle_2d against scipy's (MINPACK, same residuals,
    same start, xtol 1e-15) on noisy arcs of 170-360 deg: the same centre and radius."""
    from scipy.optimize import least_squares

    rng = np.random.default_rng(11)
    for _ in range(60):
        k = int(rng.integers(10, 400))
        t = rng.uniform(0.0, rng.uniform(np.radians(170), 2 * np.pi), k)
        c, r = rng.uniform(-20, 20, 2), rng.uniform(2.0, 30.0)
        P = c + r * np.column_stack([np.cos(t), np.sin(t)]) + rng.normal(0, 0.01, (k, 2))
        fit = fit_circle_2d(P)
        c0 = P.mean(axis=0)
        scale = np.abs(P - c0).max()
        Q = (P - c0) / scale
        x0 = np.r_[(fit.center - c0) / scale, fit.radius / scale] + rng.normal(0, 1e-3, 3)
        ref = least_squares(
            lambda x, Q=Q: np.linalg.norm(Q - x[:2], axis=1) - x[2], x0, method="lm", xtol=1e-15
        ).x
        np.testing.assert_allclose(fit.center, ref[:2] * scale + c0, rtol=0, atol=1e-9)
        assert fit.radius == pytest.approx(abs(ref[2]) * scale, abs=1e-9)


def test_plane_basis_matches_numpys_cross():
    for n in RNG.normal(size=(50, 3)):
        u, v = plane_basis(n)
        m = n / np.linalg.norm(n)
        helper = np.array([1.0, 0.0, 0.0]) if abs(m[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        w = np.cross(helper, m)
        w /= np.linalg.norm(w)
        assert np.array_equal(u, w)
        assert np.array_equal(v, np.cross(m, w))


def test_too_short_arc_reports_the_angle():
    P = circle_points(np.zeros(3), [0, 0, 1.0], 500.0, 2.0, 30)
    with pytest.raises(GeometryError, match=r"arc of [0-9.]+ deg"):
        fit_circle_3d(P)


def test_sphere_free_and_known_radius_exact():
    c = np.array([10.0, 20.0, 300.0])
    P = sphere_points(c, 6.0, 50, cap=60)
    free = fit_sphere(P)
    known = fit_sphere(P, radius_mm=6.0)
    np.testing.assert_allclose(free.center, c, atol=1e-8)
    assert free.radius_mm == pytest.approx(6.0, abs=1e-8)
    np.testing.assert_allclose(known.center, c, atol=1e-8)


def test_sphere_known_radius_from_one_stripe_circle_needs_and_uses_a_guess():
    c, r = np.array([0.0, 0.0, 200.0]), 5.0
    # a laser stripe: the sphere cut by the plane z = 197 (the side facing a camera at the origin)
    h = 3.0
    P = circle_points(c - [0, 0, h], [0, 0, 1.0], np.sqrt(r**2 - h**2), 150, 40)
    with pytest.raises(GeometryError, match="two solutions"):
        fit_sphere(P, radius_mm=r)
    fit = fit_sphere(P, radius_mm=r, center_guess=P.mean(0) + [0, 0, r])
    np.testing.assert_allclose(fit.center, c, atol=1e-8)


def test_sphere_noise_consistent_with_sigma():
    sigma, n_pts = 0.01, 300
    c = np.array([5.0, 5.0, 5.0])
    errs = [
        fit_sphere(sphere_points(c, 10.0, n_pts) + RNG.normal(0, sigma, (n_pts, 3))).center - c
        for _ in range(30)
    ]
    # full sphere: centre σ per axis ≈ σ·√(3/N)
    assert np.sqrt(np.mean(np.square(errs))) < 1.5 * sigma * np.sqrt(3 / n_pts)


rotvecs = arrays(np.float64, 3, elements=st.floats(-3.0, 3.0))
shifts = arrays(np.float64, 3, elements=st.floats(-2000.0, 2000.0))


@settings(max_examples=40, deadline=None)
@given(rotvecs, shifts)
def test_fits_are_invariant_under_rigid_motion(rv, t):
    H = from_axis_angle(rv, t)
    rng = np.random.default_rng(5)
    P_c = circle_points(np.array([1.0, 2, 3]), [0, 0.6, 0.8], 20.0, 200, 30, rng)
    P_c += rng.normal(0, 0.02, P_c.shape)
    P_s = sphere_points(np.array([0.0, 0, 0]), 8.0, 60, rng) + rng.normal(0, 0.02, (60, 3))
    c0, c1 = fit_circle_3d(P_c), fit_circle_3d(transform_points(H, P_c))
    np.testing.assert_allclose(c1.center, transform_points(H, c0.center), atol=1e-7)
    assert abs(abs(c1.normal @ transform_vectors(H, c0.normal)) - 1) < 1e-9
    assert c1.radius_mm == pytest.approx(c0.radius_mm, abs=1e-8)
    s0, s1 = fit_sphere(P_s), fit_sphere(transform_points(H, P_s))
    np.testing.assert_allclose(s1.center, transform_points(H, s0.center), atol=1e-7)
    p0, p1 = fit_plane(P_c), fit_plane(transform_points(H, P_c))
    assert abs(abs(p1.normal @ transform_vectors(H, p0.normal)) - 1) < 1e-9


@pytest.mark.parametrize(
    ("call", "reason"),
    [
        (lambda: fit_plane(np.zeros((2, 3))), "at least 3"),
        (lambda: fit_plane(np.outer(np.arange(5.0), [1, 2, 3])), "collinear"),
        (lambda: fit_line(np.ones((4, 3))), "coincide"),
        (lambda: fit_circle_3d(np.outer(np.arange(5.0), [1, 2, 3])), "collinear"),
        (lambda: fit_circle_2d(np.array([[0.0, 0], [1, 1]])), "at least 3"),
        (lambda: fit_sphere(circle_points(np.zeros(3), [0, 0, 1.0], 5, 360, 20)), "coplanar"),
        (lambda: fit_sphere(np.zeros((3, 3)), radius_mm=5.0), "coincident"),
        (lambda: fit_sphere(np.eye(4)[:, :3], radius_mm=-1.0), "positive"),
        (lambda: fit_sphere(np.full((5, 3), np.inf)), "NaN or inf"),
    ],
)
def test_degenerate_fits_raise(call, reason):
    with pytest.raises(GeometryError, match=reason):
        call()


def test_common_perpendicular_of_skew_lines():
    pair = closest_points_of_lines([0, 0, 0], [1, 0, 0], [5, 3, 10], [0, 1, 1])
    np.testing.assert_allclose(pair.c1, [5, 0, 0], atol=1e-12)
    np.testing.assert_allclose(pair.c2, [5, -3.5, 3.5], atol=1e-12)
    assert pair.angle_deg == pytest.approx(90.0)
    with pytest.raises(GeometryError, match="parallel"):
        closest_points_of_lines([0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0])
