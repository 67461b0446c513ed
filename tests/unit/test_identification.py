"""Kinematic identification from simulated tracker measurements of an SMR on the flange."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from station.geometry import from_rpy
from station.kinematics import (
    InsufficientDataError,
    RobotKinematics,
    RobotModel,
    UnidentifiableError,
    identify,
    load_robot_model,
    predict_smr_points,
    save_robot_model,
    select_parameters,
)
from station.kinematics.dh import fk_batch

UP50N = Path(__file__).resolve().parents[2] / "config" / "robots" / "up50n.toml"
H_T_B_TRUE = from_rpy(0.02, -0.03, 2.4, np.array([3200.0, -1400.0, -650.0]))
SMR_TRUE_MM = np.array([35.0, -42.0, 118.0])


@pytest.fixture(scope="module")
def nominal() -> RobotModel:
    return load_robot_model(UP50N)


def with_dh_errors(model: RobotModel, seed: int) -> RobotModel:
    """Standard DH errors on every joint: lengths ±1 mm, angles ±0.05°."""
    rng = np.random.default_rng(seed)
    n = model.n_joints
    return model.replace(
        a_mm=model.a_mm + rng.uniform(-1.0, 1.0, n),
        d_mm=model.d_mm + rng.uniform(-1.0, 1.0, n),
        alpha_rad=model.alpha_rad + np.radians(rng.uniform(-0.05, 0.05, n)),
        theta_offset_rad=model.theta_offset_rad + np.radians(rng.uniform(-0.05, 0.05, n)),
    )


def poses(model: RobotModel, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo = np.maximum(model.q_min_rad, -np.pi)
    hi = np.minimum(model.q_max_rad, np.pi)
    return rng.uniform(0.8 * lo, 0.8 * hi, (n, model.n_joints))


def measure(truth: RobotModel, Q: np.ndarray, noise_mm: float, seed: int) -> np.ndarray:
    P = predict_smr_points(truth, H_T_B_TRUE, SMR_TRUE_MM, Q)
    return P + np.random.default_rng(seed).normal(0.0, noise_mm, P.shape)


def frames_at_zero(model: RobotModel, H_t_b: np.ndarray) -> list[np.ndarray]:
    """Frames 0..n in the tracker at q = 0, by a plain DH product (independent of the package)."""
    out = [H_t_b]
    for i in range(model.n_joints):
        th, al, be = model.theta_offset_rad[i], model.alpha_rad[i], model.beta_rad[i]
        Rz = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
        Rx = np.array([[1, 0, 0], [0, np.cos(al), -np.sin(al)], [0, np.sin(al), np.cos(al)]])
        Ry = np.array([[np.cos(be), 0, np.sin(be)], [0, 1, 0], [-np.sin(be), 0, np.cos(be)]])
        A = np.eye(4)
        A[:3, :3] = Rz @ Rx @ Ry
        A[:3, 3] = Rz @ np.array([model.a_mm[i], 0.0, model.d_mm[i]])
        out.append(out[-1] @ A)
    return out


def test_noiseless_identification_predicts_holdout_and_recovers_identifiable_geometry(
    nominal: RobotModel,
) -> None:
    truth = with_dh_errors(nominal, seed=11)
    Q, Qh = poses(nominal, 60, 1), poses(nominal, 100, 2)
    result = identify(
        nominal,
        Q,
        measure(truth, Q, 0.0, 3),
        holdout_Q_rad=Qh,
        holdout_P_t_mm=measure(truth, Qh, 0.0, 4),
    )
    rep = result.report
    assert rep.holdout_rms_mm < 1e-4
    assert rep.holdout_max_mm < 1e-4
    assert rep.residual_max_mm < 1e-4
    assert rep.nominal_holdout_rms_mm > 0.5  # the injected errors matter

    # Every identifiable combination: the six joint axes (lines) and the SMR at q = 0, in T.
    true_frames = frames_at_zero(truth, H_T_B_TRUE)
    id_frames = frames_at_zero(result.model, result.H_t_b)
    for i in range(6):
        z_true, o_true = true_frames[i][:3, 2], true_frames[i][:3, 3]
        z_id, o_id = id_frames[i][:3, 2], id_frames[i][:3, 3]
        assert z_true @ z_id > 0, f"axis {i + 1}"
        assert np.linalg.norm(np.cross(z_true, z_id)) < 1e-6, f"axis {i + 1}"
        off = o_id - o_true
        assert np.linalg.norm(off - (off @ z_true) * z_true) < 1e-4, f"axis {i + 1} position"
    smr_true = true_frames[6][:3, :3] @ SMR_TRUE_MM + true_frames[6][:3, 3]
    smr_id = id_frames[6][:3, :3] @ result.p_f_smr_mm + id_frames[6][:3, 3]
    assert np.linalg.norm(smr_id - smr_true) < 1e-4

    # Parameters outside any redundancy or re-parameterisation match one to one.
    for i, k in [(0, "a"), (0, "alpha"), (2, "a"), (2, "alpha")] + [
        (j, p) for j in (3, 4) for p in ("theta", "d", "a", "alpha")
    ]:
        field = {"theta": "theta_offset_rad", "d": "d_mm", "a": "a_mm", "alpha": "alpha_rad"}[k]
        tol = 1e-6 if field.endswith("_rad") else 1e-4
        got, want = getattr(result.model, field)[i], getattr(truth, field)[i]
        assert abs(got - want) < tol, f"{nominal.joint_names[i]}.{field}"


def test_with_tracker_noise_compensation_cuts_holdout_error_at_least_fivefold(
    nominal: RobotModel,
) -> None:
    truth = with_dh_errors(nominal, seed=12)
    Q, Qh = poses(nominal, 100, 5), poses(nominal, 100, 6)
    rep = identify(
        nominal,
        Q,
        measure(truth, Q, 0.02, 7),
        holdout_Q_rad=Qh,
        holdout_P_t_mm=measure(truth, Qh, 0.02, 8),
    ).report
    assert rep.nominal_holdout_rms_mm >= 5.0 * rep.holdout_rms_mm
    # σ = 0.02 mm per axis is 0.035 mm as a 3D RMS: the fit sits at the noise floor.
    assert rep.holdout_rms_mm < 0.05
    assert rep.condition_number < 1e3


def test_redundant_parameters_are_detected_fixed_and_reported(nominal: RobotModel) -> None:
    free, fixed = select_parameters(nominal)
    reasons = {f.name: f.reason for f in fixed}
    # 6 lines × 4 + 3 for the SMR point (position-only measurements), + the compliance of L, U
    assert len(free) == 29
    assert reasons["S.theta_offset_deg"] == "redundant with base.rz_deg"
    assert reasons["S.d_mm"] == "redundant with base.tz_mm"
    for p in ("theta_offset_deg", "d_mm", "a_mm", "alpha_deg"):
        assert reasons[f"T.{p}"].startswith("redundant with smr.")
    assert reasons["L.d_mm"].startswith("Hayati link: axes of L and U are parallel")
    assert "L.beta_deg" not in reasons
    assert {f"{j}.beta_deg" for j in "SURBT"} <= set(reasons)
    for j in "SRBT":
        assert reasons[f"{j}.compliance_urad_per_nm"].startswith("identify_compliance is off")
    for j in "SLURBT":
        for h in ("cos1", "sin1", "cos2", "sin2"):
            assert reasons[f"{j}.harmonic_{h}_deg"].startswith("identify_harmonics is off")
    # base, SMR, 5 per joint, 1 compliance and 4 angle harmonics per joint
    assert len(reasons) == 16 + 24
    assert len(free) + len(reasons) == 9 + 5 * 6 + 6 + 4 * 6

    truth = with_dh_errors(nominal, seed=13)
    Q = poses(nominal, 40, 9)
    result = identify(nominal, Q, measure(truth, Q, 0.0, 10))
    names = {p.name for p in result.report.estimated}
    assert names.isdisjoint(reasons)
    assert len(names) == 29
    # Fixed parameters keep their nominal values in the identified model.
    assert result.model.theta_offset_rad[0] == nominal.theta_offset_rad[0]
    assert result.model.d_mm[0] == nominal.d_mm[0]
    assert result.model.d_mm[1] == nominal.d_mm[1]
    np.testing.assert_array_equal(result.model.a_mm[5], nominal.a_mm[5])
    assert result.model.beta_rad[1] != 0.0  # the Hayati angle of the parallel pair is estimated


def test_too_few_poses_is_an_error(nominal: RobotModel) -> None:
    Q = poses(nominal, 8, 11)
    with pytest.raises(InsufficientDataError, match="need at least 10 poses"):
        identify(nominal, Q, measure(nominal, Q, 0.0, 12))


def test_poses_that_do_not_move_a_joint_are_unidentifiable(nominal: RobotModel) -> None:
    Q = poses(nominal, 50, 13)
    Q[:, 4] = 0.3  # joint B never moves
    with pytest.raises(UnidentifiableError, match="do not excite every parameter"):
        identify(nominal, Q, measure(nominal, Q, 0.0, 14))


def test_mismatched_arrays_and_half_given_holdout_are_errors(nominal: RobotModel) -> None:
    Q = poses(nominal, 30, 15)
    P = measure(nominal, Q, 0.0, 16)
    with pytest.raises(InsufficientDataError, match="expected 30×3"):
        identify(nominal, Q, P[:-1])
    with pytest.raises(InsufficientDataError, match="measurement joints"):
        identify(nominal, Q[:, :5], P)
    with pytest.raises(InsufficientDataError, match="holdout: give both"):
        identify(nominal, Q, P, holdout_Q_rad=Q)


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_identified_model_is_a_robot_model_like_any_other(
    nominal: RobotModel, tmp_path: Path, suffix: str
) -> None:
    truth = with_dh_errors(nominal, seed=14)
    Q = poses(nominal, 40, 17)
    result = identify(nominal, Q, measure(truth, Q, 0.0, 18))
    path = tmp_path / f"identified{suffix}"
    save_robot_model(result.model, path)
    again = load_robot_model(path)
    Qh = poses(nominal, 20, 19)
    P1 = predict_smr_points(result.model, result.H_t_b, result.p_f_smr_mm, Qh)
    P2 = predict_smr_points(again, result.H_t_b, result.p_f_smr_mm, Qh)
    assert np.abs(P1 - P2).max() < 1e-9
    assert np.abs(P1 - measure(truth, Qh, 0.0, 0)).max() < 1e-4


def test_gravity_compliance_of_the_loaded_joints_is_identified(nominal: RobotModel) -> None:
    """A robot that bends under gravity (L and U, 0.35 and 0.45 µrad per N·m: up to 0.25 mrad,
    about 0.5 mm at the flange) on top of DH errors: noiseless data recover both compliances to
    1 % and predict holdout poses to 1 µm (the torques of the truth's chain differ from the
    identified chain's where a DH error sits in a parameter that is absorbed elsewhere); the rigid
    identification cannot follow the bending."""
    truth = with_dh_errors(nominal, seed=21).replace(
        compliance_rad_per_nm=np.array([0.0, 0.35e-6, 0.45e-6, 0.0, 0.0, 0.0])
    )
    Q, Qh = poses(nominal, 60, 22), poses(nominal, 100, 23)
    P, Ph = measure(truth, Q, 0.0, 24), measure(truth, Qh, 0.0, 25)
    result = identify(nominal, Q, P, holdout_Q_rad=Qh, holdout_P_t_mm=Ph)
    np.testing.assert_allclose(
        result.model.compliance_rad_per_nm[1:3], [0.35e-6, 0.45e-6], rtol=1e-2
    )
    assert result.report.holdout_max_mm < 1e-3
    rigid = identify(
        nominal.replace(identify_compliance=(False,) * 6), Q, P, holdout_Q_rad=Qh, holdout_P_t_mm=Ph
    )
    assert rigid.report.holdout_max_mm > 100 * result.report.holdout_max_mm
    # the identified model bends the same way in both FK paths
    kin = RobotKinematics(result.model)
    np.testing.assert_allclose(
        np.stack([kin.fk(q) for q in Qh[:5]]), fk_batch(result.model, Qh[:5]), atol=1e-9
    )


def test_parameter_covariance_predicts_the_holdout_error(nominal: RobotModel) -> None:
    """The residual-scaled covariance through `point_jacobian` predicts the identified model's
    own error at poses it was not fitted to (the holdout against the noiseless truth)."""
    from station.kinematics.identification import point_jacobian

    truth = with_dh_errors(nominal, seed=13)
    Q, Qh = poses(nominal, 60, 9), poses(nominal, 200, 10)
    result = identify(nominal, Q, measure(truth, Q, 0.02, 11))
    assert result.sigma_fit_mm == pytest.approx(0.02, rel=0.25)
    assert result.covariance.shape == (len(result.parameters),) * 2
    err = predict_smr_points(result.model, result.H_t_b, result.p_f_smr_mm, Qh) - measure(
        truth, Qh, 0.0, 0
    )
    names = tuple(n for n in result.parameters if not n.startswith("smr."))
    keep = [i for i, n in enumerate(result.parameters) if not n.startswith("smr.")]
    J = point_jacobian(result.model, result.H_t_b, Qh, result.p_f_smr_mm, names)
    # the SMR offset is estimated too: add its columns (the flange frame carries them)
    J_smr = fk_batch(result.model, Qh)[:, :3, :3]
    J_smr = result.H_t_b[:3, :3] @ J_smr
    smr = [i for i, n in enumerate(result.parameters) if n.startswith("smr.")]
    Jall = np.concatenate([J, J_smr], axis=2)
    cov = result.covariance[np.ix_(keep + smr, keep + smr)]
    predicted = np.einsum("nij,jk,nik->n", Jall, cov, Jall)  # trace of each 3×3
    observed = np.sum(err**2, axis=1)
    assert 0.5 < observed.mean() / predicted.mean() < 2.0


def test_point_jacobian_matches_finite_differences(nominal: RobotModel) -> None:
    from station.kinematics.identification import point_jacobian

    Q = poses(nominal, 3, 12)
    p_f = np.array([10.0, 20.0, 250.0])
    J = point_jacobian(nominal, H_T_B_TRUE, Q, p_f, ("U.a_mm", "B.alpha_deg", "base.tx_mm"))

    def points(model: RobotModel, H: np.ndarray) -> np.ndarray:
        return predict_smr_points(model, H, p_f, Q)

    h = 1e-6
    da = (
        points(nominal.replace(a_mm=nominal.a_mm + h * np.eye(6)[2]), H_T_B_TRUE)
        - points(nominal, H_T_B_TRUE)
    ) / h
    dal = (
        points(nominal.replace(alpha_rad=nominal.alpha_rad + h * np.eye(6)[4]), H_T_B_TRUE)
        - points(nominal, H_T_B_TRUE)
    ) / h
    H = H_T_B_TRUE.copy()
    H[:3, 3] += h * H[:3, 0]
    dtx = (points(nominal, H) - points(nominal, H_T_B_TRUE)) / h
    assert np.allclose(J[:, :, 0], da, atol=1e-4)
    assert np.allclose(J[:, :, 1], dal, atol=1e-2)
    assert np.allclose(J[:, :, 2], dtx, atol=1e-4)
    with pytest.raises(ValueError, match="not parameters"):
        point_jacobian(nominal, H_T_B_TRUE, Q, p_f, ("nope",))
