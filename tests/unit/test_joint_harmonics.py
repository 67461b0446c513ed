"""Joint-angle harmonic terms in the robot model: the file, every FK the station computes
(fk_batch, Pinocchio), the identification's Jacobian and the recovery of harmonic amplitudes
from tracker data, with holdout poses."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from station.calibration.campaign import identification_jacobian
from station.geometry import from_rpy
from station.kinematics import (
    RobotKinematics,
    identify,
    load_robot_model,
    predict_smr_points,
    save_robot_model,
    select_parameters,
)
from station.kinematics.dh import fk_batch
from station.kinematics.errors import KinematicsError
from station.kinematics.identification import _chain, _Layout

UP50N = Path(__file__).resolve().parents[2] / "config" / "robots" / "up50n.toml"
H_T_B = from_rpy(0.02, -0.03, 2.4, np.array([3200.0, -1400.0, -650.0]))
SMR_MM = np.array([35.0, -42.0, 118.0])


@pytest.fixture(scope="module")
def nominal():
    return load_robot_model(UP50N)


def _harmonic_truth(model, seed=5, sigma_deg=(0.002, 0.001)):
    rng = np.random.default_rng(seed)
    scale = np.radians([sigma_deg[0], sigma_deg[0], sigma_deg[1], sigma_deg[1]])
    return model.replace(harmonics_rad=rng.normal(0.0, 1.0, (model.n_joints, 4)) * scale)


def _poses(model, n, seed):
    rng = np.random.default_rng(seed)
    lo, hi = np.maximum(model.q_min_rad, -np.pi), np.minimum(model.q_max_rad, np.pi)
    return rng.uniform(0.8 * lo, 0.8 * hi, (n, model.n_joints))


def test_harmonics_add_to_each_joint_angle_in_every_fk(nominal):
    truth = _harmonic_truth(nominal)
    assert truth.harmonic
    assert not nominal.harmonic
    Q = _poses(nominal, 30, 1)
    h = truth.harmonics_rad
    once = h[:, 0] * np.cos(Q) + h[:, 1] * np.sin(Q)
    expected_q = Q + once + h[:, 2] * np.cos(2 * Q) + h[:, 3] * np.sin(2 * Q)
    assert np.allclose(truth.harmonic_joints(Q), expected_q, atol=1e-15)
    assert np.allclose(fk_batch(truth, Q), fk_batch(nominal, expected_q), atol=1e-9)
    kin = RobotKinematics(truth)
    for q, H in zip(Q, fk_batch(truth, Q), strict=True):
        assert np.allclose(kin.fk(q), H, atol=1e-8)
    moved = np.linalg.norm(fk_batch(truth, Q)[:, :3, 3] - fk_batch(nominal, Q)[:, :3, 3], axis=1)
    assert 0.005 < moved.max() < 0.3  # thousandths of a degree at the UP50N's reach


def test_the_model_file_round_trips_the_harmonics(nominal, tmp_path):
    truth = _harmonic_truth(nominal).replace(identify_harmonics=(True,) * 6)
    save_robot_model(truth, tmp_path / "m.toml")
    back = load_robot_model(tmp_path / "m.toml")
    assert np.allclose(back.harmonics_rad, truth.harmonics_rad, atol=1e-15)
    assert back.identify_harmonics == (True,) * 6
    with pytest.raises(KinematicsError, match="harmonics_rad"):
        nominal.replace(harmonics_rad=np.zeros((6, 3)))


def test_the_identification_jacobian_of_the_harmonics_is_the_finite_difference_one(nominal):
    model = _harmonic_truth(nominal).replace(identify_harmonics=(True,) * 6)
    Q = _poses(model, 8, 2)
    x = np.zeros(len(_Layout.of(model).names))
    x[6:9] = SMR_MM
    _, J = _chain(model, np.eye(4), x, Q, True)
    J_fd = identification_jacobian(model, Q, SMR_MM)
    n = model.n_joints
    cols = [_Layout.harmonic_index(n, i, k) for i in range(n) for k in range(4)]
    assert np.allclose(J[:, :, cols], J_fd[:, :, cols], atol=1e-5)
    free, fixed = select_parameters(model)
    names = _Layout.of(model).names
    kept = {names[i] for i in free}
    # 29 without harmonics; with them all 24 are structurally identifiable (a harmonic of q_i
    # is not a constant offset, and the SMR sits off the flange axis)
    assert len(kept) == 29 + 24
    assert not [f for f in fixed if "harmonic" in f.name]


def test_harmonics_are_identified_and_judged_on_holdout_poses(nominal):
    truth = _harmonic_truth(nominal, seed=11)
    Q, Qh = _poses(nominal, 200, 3), _poses(nominal, 100, 4)
    rng = np.random.default_rng(7)
    P = predict_smr_points(truth, H_T_B, SMR_MM, Q) + rng.normal(0, 0.005, (len(Q), 3))
    Ph = predict_smr_points(truth, H_T_B, SMR_MM, Qh) + rng.normal(0, 0.005, (len(Qh), 3))
    without = identify(nominal, Q, P, smr_guess_mm=SMR_MM, holdout_Q_rad=Qh, holdout_P_t_mm=Ph)
    fit = nominal.replace(identify_harmonics=(True,) * 6)
    with_h = identify(fit, Q, P, smr_guess_mm=SMR_MM, holdout_Q_rad=Qh, holdout_P_t_mm=Ph)
    assert with_h.report.holdout_rms_mm is not None
    assert without.report.holdout_rms_mm is not None
    # the harmonics explain what DH cannot: the holdout falls to the tracker noise
    assert with_h.report.holdout_rms_mm < 0.5 * without.report.holdout_rms_mm
    assert with_h.report.holdout_rms_mm < 0.015
    assert with_h.model.harmonic
    n_h = sum("harmonic" in p for p in with_h.parameters)
    assert n_h > 0
    assert with_h.covariance.shape == (len(with_h.parameters),) * 2
    # the identified model carries them into the FK: its own prediction is the fit's
    p = predict_smr_points(with_h.model, with_h.H_t_b, with_h.p_f_smr_mm, Qh)
    assert np.sqrt(np.mean(np.sum((p - Ph) ** 2, axis=1))) == pytest.approx(
        with_h.report.holdout_rms_mm, rel=1e-6
    )
