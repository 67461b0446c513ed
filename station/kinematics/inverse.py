"""Numerical inverse kinematics: damped least squares (Levenberg-Marquardt) with joint limits.

The pose error is (p_target − p_tool in mm, log(R_target · R_toolᵀ) in rad), both in the base
frame; rotation errors are weighted by `orientation_scale_mm` (mm per rad) so both parts count
alike. Joint limits are enforced by clamping each step. When the constrained solve fails, an
unconstrained solve from the same seed tells the failure kind apart:

- it converges, but only outside the limits (after 2π shifts)      → JointLimitError;
- it stalls at a singular configuration (the workspace boundary),
  or the target is beyond the arm's total link length              → UnreachableError;
- anything else (iteration budget, a regular local minimum)        → NoConvergenceError.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from station.geometry import GeometryError, check_transform
from station.kinematics.errors import (
    JointLimitError,
    KinematicsError,
    NoConvergenceError,
    UnreachableError,
)
from station.kinematics.kinematics import RobotKinematics, require_kinematics
from station.kinematics.robot_model import RobotModel

# Relative damping bounds (fraction of the largest diagonal entry of AᵀA).
_MU_START = 1e-4
_MU_MIN = 1e-15
_MU_STALL = 1e8
# σ_min/σ_max of the weighted Jacobian below this at a stall: a singular (boundary) configuration.
_SINGULAR_RATIO = 1e-3
_MAX_STEP_RAD = 0.5
TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class IKSolution:
    """Joint angles (model convention, rad) reaching the target within the tolerances."""

    q_rad: np.ndarray
    iterations: int
    position_error_mm: float
    rotation_error_rad: float


@dataclass
class _Run:
    q: np.ndarray
    converged: bool
    stalled: bool
    position_error_mm: float
    rotation_error_rad: float
    iterations: int


def _pose_error(H_b_target: np.ndarray, H_b_tool: np.ndarray) -> np.ndarray:
    e = np.empty(6)
    e[:3] = H_b_target[:3, 3] - H_b_tool[:3, 3]
    e[3:] = pin.log3(H_b_target[:3, :3] @ H_b_tool[:3, :3].T)
    return e


def _solve(
    kin: RobotKinematics,
    H_b_target: np.ndarray,
    q0: np.ndarray,
    tool: np.ndarray,
    use_limits: bool,
    position_tol_mm: float,
    rotation_tol_rad: float,
    max_iterations: int,
    w: np.ndarray,
) -> _Run:
    lo, hi = kin.model.q_min_rad, kin.model.q_max_rad
    q = np.clip(q0, lo, hi) if use_limits else q0.copy()
    e = _pose_error(H_b_target, kin.fk(q) @ tool)
    cost = float(np.sum((w * e) ** 2))
    mu = _MU_START
    for it in range(max_iterations):
        pos, rot = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
        if pos < position_tol_mm and rot < rotation_tol_rad:
            return _Run(q, True, False, pos, rot, it)
        A = w[:, None] * kin.jacobian(q, tool)
        AtA = A.T @ A
        Atb = A.T @ (w * e)
        scale = float(np.max(np.diag(AtA))) or 1.0
        while True:  # raise the damping until the step lowers the cost
            dq = np.linalg.solve(AtA + mu * scale * np.eye(len(q)), Atb)
            dq *= min(1.0, _MAX_STEP_RAD / max(float(np.max(np.abs(dq))), 1e-300))
            q_new = np.clip(q + dq, lo, hi) if use_limits else q + dq
            e_new = _pose_error(H_b_target, kin.fk(q_new) @ tool)
            cost_new = float(np.sum((w * e_new) ** 2))
            if cost_new < cost:
                q, e, cost = q_new, e_new, cost_new
                mu = max(mu / 3.0, _MU_MIN)
                break
            mu *= 10.0
            if mu > _MU_STALL:
                return _Run(q, False, True, pos, rot, it + 1)
    pos, rot = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
    return _Run(
        q, pos < position_tol_mm and rot < rotation_tol_rad, False, pos, rot, max_iterations
    )


def _shift_into_limits(
    q: np.ndarray, seed: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> np.ndarray:
    """q with each angle moved by a multiple of 2π into [lo, hi] (nearest the seed); NaN if none."""
    out = np.full_like(q, np.nan)
    for i in range(len(q)):
        turns = np.arange(np.ceil((lo[i] - q[i]) / TWO_PI), np.floor((hi[i] - q[i]) / TWO_PI) + 1)
        if len(turns):
            cands = q[i] + TWO_PI * turns
            out[i] = cands[np.argmin(np.abs(cands - seed[i]))]
    return out


def _seeds(seed: np.ndarray, lo: np.ndarray, hi: np.ndarray, restarts: int) -> list[np.ndarray]:
    """The seed, then up to `restarts` alternatives: wrist flip (6 joints), pseudo-random."""
    out = [seed]
    if len(seed) == 6:
        flipped = seed + np.array([0.0, 0.0, 0.0, np.pi, 0.0, np.pi])
        flipped[4] = -seed[4]
        out.append(flipped)
    rng = np.random.default_rng(0)
    finite_lo, finite_hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
    while len(out) < restarts + 1:
        out.append(rng.uniform(finite_lo, finite_hi))
    return out[: restarts + 1]


def _reach_bound_mm(kin: RobotKinematics) -> float:
    m = kin.model
    return float(np.sum(np.hypot(m.a_mm, m.d_mm)))


def ik(
    robot: RobotKinematics | RobotModel,
    H_b_target: np.ndarray,
    q_seed_rad: np.ndarray,
    tool: np.ndarray | None = None,
    *,
    position_tol_mm: float = 1e-7,
    rotation_tol_rad: float = 1e-9,
    max_iterations: int = 200,
    orientation_scale_mm: float = 1000.0,
    restarts: int = 24,
) -> IKSolution:
    """Joint angles q (rad, model convention) with H_b_f(q) · H_f_tool = H_b_target.

    `tool` is H_f_tool; None uses the model's tool (the flange when it has none); pass
    np.eye(4) to solve for the flange of a model with a tool. The solution is the one the solver
    reaches from `q_seed_rad`, within the joint limits; when that solve fails, up to `restarts`
    further seeds are tried (the seed with the wrist flipped, q4 + π, −q5, q6 + π, then
    deterministic pseudo-random joint vectors within the limits), so a solution may then lie on
    another branch. Raises UnreachableError, JointLimitError or NoConvergenceError (all IKError),
    classified from the unconstrained solve from `q_seed_rad`.
    """
    kin = require_kinematics(robot)
    m = kin.model
    try:
        target = check_transform(H_b_target, "H_b_target")
        tool_H = m.tool if tool is None else check_transform(tool, "tool (H_f_tool)")
    except GeometryError as exc:
        raise KinematicsError(str(exc)) from None
    seed = m.check_joints(q_seed_rad, "q_seed_rad")
    p_flange = target[:3, 3] - target[:3, :3] @ tool_H[:3, 3]
    reach = _reach_bound_mm(kin)
    if np.linalg.norm(p_flange) > reach:
        raise UnreachableError(
            f"target flange origin {np.round(p_flange, 3).tolist()} mm is "
            f"{np.linalg.norm(p_flange):.1f} mm from the base origin, beyond the total link "
            f"length {reach:.1f} mm of robot {m.name}"
        )
    w = np.array([1.0, 1.0, 1.0, orientation_scale_mm, orientation_scale_mm, orientation_scale_mm])
    args = (position_tol_mm, rotation_tol_rad, max_iterations, w)
    iterations = 0
    for start in _seeds(seed, m.q_min_rad, m.q_max_rad, restarts):
        run = _solve(kin, target, start, tool_H, True, *args)
        iterations += run.iterations
        if run.converged:
            return IKSolution(run.q, iterations, run.position_error_mm, run.rotation_error_rad)

    free = _solve(kin, target, seed, tool_H, False, *args)
    if free.converged:
        shifted = _shift_into_limits(free.q, seed, m.q_min_rad, m.q_max_rad)
        if np.all(np.isfinite(shifted)):
            e = _pose_error(target, kin.fk(shifted) @ tool_H)
            return IKSolution(
                shifted,
                iterations + free.iterations,
                float(np.linalg.norm(e[:3])),
                float(np.linalg.norm(e[3:])),
            )
        bad = np.flatnonzero(~np.isfinite(shifted))
        detail = ", ".join(
            f"{m.joint_names[i]} = {np.degrees(free.q[i]):.3f}° not in "
            f"[{np.degrees(m.q_min_rad[i]):.1f}, {np.degrees(m.q_max_rad[i]):.1f}]°"
            for i in bad
        )
        raise JointLimitError(f"robot {m.name}: the solution near the seed violates: {detail}")

    sv = np.linalg.svd(w[:, None] * kin.jacobian(free.q, tool_H), compute_uv=False)
    where = (
        f"closest pose {free.position_error_mm:.4g} mm, "
        f"{np.degrees(free.rotation_error_rad):.4g}° from the target"
    )
    if free.stalled and sv[-1] < _SINGULAR_RATIO * sv[0]:
        raise UnreachableError(
            f"robot {m.name}: target outside the workspace: the solver stopped at a singular "
            f"configuration (σ_min/σ_max = {sv[-1] / sv[0]:.2g}), {where}"
        )
    reason = "stalled at a local minimum" if free.stalled else f"{max_iterations} iterations used"
    raise NoConvergenceError(f"robot {m.name}: IK did not converge ({reason}), {where}")
