"""Inverse kinematics: FK round trips over the workspace and the three failure kinds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from station.geometry import pose_difference
from station.kinematics import (
    JointLimitError,
    KinematicsError,
    NoConvergenceError,
    RobotKinematics,
    RobotModel,
    UnreachableError,
    ik,
    load_robot_model,
)

UP50N = Path(__file__).resolve().parents[2] / "config" / "robots" / "up50n.toml"
HOME_SEED = np.radians([0.0, 10.0, -10.0, 0.0, -30.0, 0.0])


@pytest.fixture(scope="module")
def up50n() -> RobotModel:
    return load_robot_model(UP50N)


@pytest.fixture(scope="module")
def kin(up50n: RobotModel) -> RobotKinematics:
    return RobotKinematics(up50n)


def sensor_tool() -> np.ndarray:
    """A sensor 250 mm out from the flange, offset and tilted (H_f_tool)."""
    c, s = np.cos(0.3), np.sin(0.3)
    H = np.eye(4)
    H[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    H[:3, 3] = (20.0, 60.0, 250.0)
    return H


def random_joints(model: RobotModel, rng: np.random.Generator, n: int) -> np.ndarray:
    """Joint vectors inside the limits (wide joints folded into ±180°)."""
    lo = np.maximum(model.q_min_rad, -np.pi) + 0.02
    hi = np.minimum(model.q_max_rad, np.pi) - 0.02
    return rng.uniform(lo, hi, (n, model.n_joints))


def assert_reaches(kin, q, target, tool) -> None:
    H = kin.fk_tool(q, tool)
    assert np.linalg.norm(H[:3, 3] - target[:3, 3]) < 1e-6  # mm
    assert pose_difference(H, target)[1] < 1e-7  # deg
    assert np.all(kin.model.within_limits(q))


@pytest.mark.parametrize("tool", [None, "sensor"])
def test_ik_round_trips_fk_from_a_nearby_seed(kin: RobotKinematics, tool) -> None:
    tool = sensor_tool() if tool else np.eye(4)
    rng = np.random.default_rng(3)
    for q in random_joints(kin.model, rng, 400):
        target = kin.fk_tool(q, tool)
        sol = ik(kin, target, q + rng.normal(0.0, 0.2, 6), tool=tool)
        assert_reaches(kin, sol.q_rad, target, tool)
        assert sol.position_error_mm < 1e-6


def test_ik_round_trips_fk_from_a_fixed_home_seed(kin: RobotKinematics) -> None:
    tool = sensor_tool()
    rng = np.random.default_rng(4)
    for q in random_joints(kin.model, rng, 150):
        target = kin.fk_tool(q, tool)
        sol = ik(kin, target, HOME_SEED, tool=tool)
        assert_reaches(kin, sol.q_rad, target, tool)


def test_ik_uses_the_models_tool_by_default(up50n: RobotModel) -> None:
    kin = RobotKinematics(up50n.replace(H_f_tool=sensor_tool()))
    q = np.radians([20, 40, -10, 30, -50, 60])
    sol = ik(kin, kin.fk_tool(q), q + 0.1)
    assert_reaches(kin, sol.q_rad, kin.fk_tool(q), sensor_tool())


def test_target_beyond_total_link_length_is_unreachable(kin: RobotKinematics) -> None:
    target = kin.fk(np.zeros(6))
    target[0, 3] = 3000.0
    with pytest.raises(UnreachableError, match=r"beyond the total link length 2325\.0 mm"):
        ik(kin, target, HOME_SEED)


def test_target_just_outside_the_workspace_is_unreachable(kin: RobotKinematics) -> None:
    """At shoulder height the UP50N reaches 145 + 870 + √(110² + 1025²) + 175 ≈ 2220.9 mm."""
    target = kin.fk(np.zeros(6))
    target[:3, 3] = (2250.0, 0.0, 0.0)
    with pytest.raises(UnreachableError, match="singular configuration") as exc:
        ik(kin, target, HOME_SEED)
    assert "closest pose 29.1" in str(exc.value)


def test_solution_outside_the_joint_limits_raises_joint_limit_error(up50n: RobotModel) -> None:
    lo, hi = up50n.q_min_rad.copy(), up50n.q_max_rad.copy()
    lo[4], hi[4] = np.radians(-100.0), np.radians(100.0)
    kin = RobotKinematics(up50n.replace(q_min_rad=lo, q_max_rad=hi))
    q = np.radians([20, 30, -20, 40, 124, 30])
    with pytest.raises(JointLimitError, match=r"B = 124\.000° not in \[-100\.0, 100\.0\]°"):
        ik(kin, kin.fk(q), q + 0.05, restarts=0)


def test_iteration_budget_exhausted_raises_no_convergence(kin: RobotKinematics) -> None:
    q = np.radians([20, 30, -20, 40, 60, 30])
    with pytest.raises(NoConvergenceError, match="2 iterations used"):
        ik(kin, kin.fk(q), np.zeros(6), max_iterations=2, restarts=0)


def test_bad_target_or_seed_is_rejected(kin: RobotKinematics) -> None:
    with pytest.raises(KinematicsError, match="H_b_target"):
        ik(kin, np.ones((4, 4)), HOME_SEED)
    with pytest.raises(KinematicsError, match="q_seed_rad: expected 6"):
        ik(kin, kin.fk(np.zeros(6)), np.zeros(3))
