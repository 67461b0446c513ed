"""Method 2c pose campaign: the identification Jacobian, D-optimal choice, box and errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from station.calibration.campaign import (
    WorkspaceBox,
    candidate_poses,
    condition_number,
    identification_jacobian,
    plan_campaign,
)
from station.calibration.errors import CalibrationError
from station.geometry import from_rpy
from station.kinematics import (
    RobotModel,
    fk_batch,
    identify,
    load_robot_model,
    predict_smr_points,
    select_parameters,
)

UP50N = Path(__file__).resolve().parents[2] / "config" / "robots" / "up50n.toml"
SMR_MM = (50.0, -20.0, 70.0)


@pytest.fixture(scope="module")
def nominal() -> RobotModel:
    return load_robot_model(UP50N)


def test_jacobian_columns_match_finite_differences(nominal: RobotModel) -> None:
    Q = np.random.default_rng(0).uniform(-1.0, 1.0, (5, 6))
    J = identification_jacobian(nominal, Q, SMR_MM)
    s = np.array(SMR_MM)
    # SMR offset column y, and the a of joint 3 (index 9 + 5·2 + 2), by plain differences
    h = 1e-4
    dp = (
        predict_smr_points(nominal, np.eye(4), s + [0, h, 0], Q)
        - predict_smr_points(nominal, np.eye(4), s - [0, h, 0], Q)
    ) / (2 * h)
    assert np.allclose(J[:, :, 7], dp, atol=1e-8)
    m_hi = nominal.replace(a_mm=nominal.a_mm + [0, 0, h, 0, 0, 0])
    m_lo = nominal.replace(a_mm=nominal.a_mm - [0, 0, h, 0, 0, 0])
    dp = (predict_smr_points(m_hi, np.eye(4), s, Q) - predict_smr_points(m_lo, np.eye(4), s, Q)) / (
        2 * h
    )
    assert np.allclose(J[:, :, 9 + 5 * 2 + 2], dp, atol=1e-6)
    # the identifiable set is exactly the column rank of the full Jacobian
    free, _ = select_parameters(nominal)
    Jf = J.reshape(-1, J.shape[-1])
    Q40 = np.random.default_rng(1).uniform(-2.0, 2.0, (40, 6))
    J40 = identification_jacobian(nominal, Q40, SMR_MM).reshape(-1, J.shape[-1])
    assert np.linalg.matrix_rank(J40[:, free] / np.linalg.norm(J40[:, free], axis=0)) == len(free)
    assert Jf.shape == (15, 69)  # 9 + 10 per joint (5 DH, compliance, 4 harmonics)


def test_campaign_poses_lie_in_the_box_and_condition_well(nominal: RobotModel) -> None:
    box = WorkspaceBox()
    plan = plan_campaign(nominal, 40, SMR_MM, box=box, seed=3)
    assert plan.q_rad.shape == (40, 6)
    assert np.all(nominal.within_limits(plan.q_rad))
    t = fk_batch(nominal, plan.q_rad)[:, :3, 3]
    for axis, (lo, hi) in enumerate((box.x_mm, box.y_mm, box.z_mm)):
        assert np.all((t[:, axis] >= lo) & (t[:, axis] <= hi))
    assert np.all(np.abs(plan.q_rad[:, 4]) >= np.radians(box.min_wrist_bend_deg))
    assert np.allclose(nominal.joints_from_controller(plan.q_ctrl_rad), plan.q_rad)
    free, _ = select_parameters(nominal)
    assert plan.parameters == len(free)
    assert plan.condition_number < 40.0
    # identify's own figure on the same poses (noise-free nominal data) is of the same order
    P = predict_smr_points(
        nominal,
        from_rpy(0.1, 0.0, 2.0, np.array([3000.0, -1000, -500])),
        np.array(SMR_MM),
        plan.q_rad,
    )
    report = identify(nominal, plan.q_rad, P, smr_guess_mm=SMR_MM).report
    assert report.condition_number == pytest.approx(plan.condition_number, rel=0.3)
    assert plan.to_dict()["poses"] == 40


def test_d_optimal_choice_beats_random_poses(nominal: RobotModel) -> None:
    plan = plan_campaign(nominal, 30, SMR_MM, seed=5)
    free, _ = select_parameters(nominal)
    pool = candidate_poses(nominal, WorkspaceBox(), 600, np.random.default_rng(6))
    rng = np.random.default_rng(7)
    random_conds = [
        condition_number(
            identification_jacobian(nominal, pool[rng.choice(600, 30, False)], SMR_MM)[:, :, free]
        )
        for _ in range(5)
    ]
    assert plan.condition_number < min(random_conds)


def test_local_campaign_stays_near_the_given_postures(nominal: RobotModel) -> None:
    centres = np.radians(
        [[40.0, -40.0, -45.0, 80.0, -50.0, 90.0], [-30.0, -55.0, -65.0, -95.0, -30.0, 100.0]]
    )
    spread = np.radians(20.0)
    wide = WorkspaceBox(x_mm=(-3000, 3000), y_mm=(-3000, 3000), z_mm=(-3000, 3000))
    plan = plan_campaign(
        nominal, 30, SMR_MM, box=wide, around_q_rad=centres, spread_rad=spread, max_condition=1e3
    )
    nearest = np.min(np.abs(plan.q_rad[:, None, :] - centres[None]).max(axis=2), axis=1)
    assert np.all(nearest <= spread + 1e-12)


def test_campaign_errors(nominal: RobotModel) -> None:
    with pytest.raises(CalibrationError, match="needs at least 11"):
        plan_campaign(nominal, 5, SMR_MM)
    tiny = WorkspaceBox(x_mm=(5000.0, 5001.0))
    with pytest.raises(CalibrationError, match="widen the box"):
        plan_campaign(nominal, 20, SMR_MM, box=tiny, candidates=50)
    with pytest.raises(CalibrationError, match="x_mm must be"):
        WorkspaceBox(x_mm=(10.0, 0.0))
