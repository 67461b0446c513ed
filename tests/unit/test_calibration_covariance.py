"""Calibration covariances: the first-order rules against Monte Carlo of the same operations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from station.calibration import covariance as cv
from station.calibration.errors import CalibrationError
from station.geometry import from_rpy, register_points


def perturbed(H: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """H · Exp(ξ) with ξ = (rotation vector, translation) as `point_in_w` applies it."""
    E = np.eye(4)
    E[:3, :3] = Rotation.from_rotvec(xi[:3]).as_matrix()
    E[:3, 3] = xi[3:]
    return H @ E


def sample_cov(rng: np.random.Generator, cov: np.ndarray, m: int) -> np.ndarray:
    return rng.multivariate_normal(np.zeros(6), cov, m)


def test_chain_and_inverse_covariance_match_monte_carlo() -> None:
    rng = np.random.default_rng(1)
    A = from_rpy(0.3, -0.2, 1.1, np.array([1200.0, -300.0, 500.0]))
    B = from_rpy(-0.5, 0.4, 0.2, np.array([-100.0, 800.0, 40.0]))
    ca = np.diag([1e-8, 2e-8, 1e-8, 1e-4, 4e-4, 1e-4])
    cb = np.diag([4e-8, 1e-8, 1e-8, 9e-4, 1e-4, 1e-4])
    H0 = A @ B
    draws = [
        cv.pose_log(H0, perturbed(A, a) @ perturbed(B, b))
        for a, b in zip(sample_cov(rng, ca, 4000), sample_cov(rng, cb, 4000), strict=True)
    ]
    mc = np.cov(np.array(draws).T)
    lin = cv.chain_covariance([A, B], [ca, cb])
    assert np.allclose(np.sqrt(np.diag(mc)), np.sqrt(np.diag(lin)), rtol=0.08)
    inv = [
        cv.pose_log(np.linalg.inv(A), np.linalg.inv(perturbed(A, a)))
        for a in sample_cov(rng, ca, 4000)
    ]
    assert np.allclose(
        np.sqrt(np.diag(np.cov(np.array(inv).T))),
        np.sqrt(np.diag(cv.inverse_covariance(A, ca))),
        rtol=0.08,
    )
    with pytest.raises(CalibrationError, match="2 transforms, 1 covariances"):
        cv.chain_covariance([A, B], [ca])


def test_registration_covariance_matches_refits_of_noisy_points() -> None:
    rng = np.random.default_rng(2)
    P_b = np.array([[0.0, 0.0, 0.0], [110.0, 0.0, 5.0], [0.0, 90.0, -5.0], [110.0, 90.0, 30.0]])
    H = from_rpy(0.1, 0.2, -0.3, np.array([3000.0, -1200.0, 800.0]))
    P_a = P_b @ H[:3, :3].T + H[:3, 3]
    sigma = 0.02
    xi, residuals = [], []
    for _ in range(3000):
        reg = register_points(P_b, P_a + rng.normal(0.0, sigma, P_a.shape))
        xi.append(cv.pose_log(H, reg.H_a_b))
        residuals.append(reg.residuals_mm)
    mc = np.cov(np.array(xi).T)
    lin = cv.registration_covariance(P_b, sigma)
    assert np.allclose(np.sqrt(np.diag(mc)), np.sqrt(np.diag(lin)), rtol=0.08)
    # the pooled residual σ recovers the point noise
    assert cv.residual_sigma(residuals) == pytest.approx(sigma, rel=0.03)
    with pytest.raises(CalibrationError, match="collinear"):
        cv.registration_covariance(np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]), sigma)
    with pytest.raises(CalibrationError, match="more than two points"):
        cv.residual_sigma([[0.1, 0.2]])


def test_handeye_covariance_is_small_at_the_working_point() -> None:
    rng = np.random.default_rng(3)
    H = from_rpy(0.0, 0.1, 0.2, np.array([0.0, 50.0, 200.0]))
    c = np.array([0.0, 0.0, 205.0])
    # estimates that agree at the working point c and scatter in rotation about it
    estimates = []
    for _ in range(3):
        R = Rotation.from_rotvec(rng.normal(0.0, 1e-3, 3)).as_matrix()
        E = np.eye(4)
        E[:3, :3] = R
        E[:3, 3] = c - R @ c
        estimates.append(H @ E)
    cov = cv.handeye_covariance(estimates, H, c)
    J = np.hstack([-cv.skew(c), np.eye(3)])
    at_c = J @ cov @ J.T
    assert np.sqrt(np.trace(at_c)) < 1e-9  # translation at c: none
    assert np.sqrt(np.trace(cov[:3, :3])) > 5e-4  # the rotation scatter is kept
    with pytest.raises(CalibrationError, match="at least two"):
        cv.handeye_covariance(estimates[:1], H, c)


def test_mount_covariance_is_two_mounts_of_the_key_carried_to_the_sensor() -> None:
    from types import SimpleNamespace

    from station.calibration.artefact_config import KeyInterface

    key = KeyInterface(mount_repeatability_mm=0.005, mount_repeatability_deg=0.003)
    cell = SimpleNamespace(artefacts=SimpleNamespace(key=key))
    H_k_s = from_rpy(0.1, -0.2, 0.3, (10.0, 0.0, 60.0))  # the sensor's origin near the key
    cov = cv.mount_covariance(H_k_s, cell)  # type: ignore[arg-type]
    # Monte Carlo of the two mounts: H_w_k · Exp(ξ1) · H_k_s against H_w_k · Exp(ξ2) · H_k_s
    rng = np.random.default_rng(5)
    sig = np.array([np.radians(0.003)] * 3 + [0.005] * 3)
    p_s = np.array([0.0, 0.0, 200.0])
    d = []
    for _ in range(4000):
        a = perturbed(np.eye(4), rng.normal(0.0, sig)) @ H_k_s  # the mount at the key's origin
        b = perturbed(np.eye(4), rng.normal(0.0, sig)) @ H_k_s
        d.append((a[:3, :3] - b[:3, :3]) @ p_s + a[:3, 3] - b[:3, 3])
    J = np.hstack([-cv.skew(p_s), np.eye(3)])
    predicted = np.trace(J @ cov @ J.T)
    assert np.mean(np.sum(np.array(d) ** 2, axis=1)) == pytest.approx(predicted, rel=0.08)
    none = SimpleNamespace(artefacts=SimpleNamespace(key=None))
    assert not cv.mount_covariance(H_k_s, none).any()  # type: ignore[arg-type]
