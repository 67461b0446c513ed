"""DH link transforms and vectorised forward kinematics in numpy (mm, rad).

Link i: `A_i = Rz(q_i + theta_offset_i) · M_i` with the constant part
`M_i = Tz(d_i) · Tx(a_i) · Rx(alpha_i) · Ry(beta_i)`.

Gravity compliance: a model with non-zero `compliance_rad_per_nm` is evaluated at the deflected
joints q + Δq, Δq_i = c_i · τ_i(q), where τ_i is the gravity torque (N·m) of links i..n about
joint i's axis from the nominal mass model, on the rigid chain at q, base z up. A model with
joint-angle harmonics is evaluated at q + h(q) (`RobotModel.harmonic_joints`), deflected there.
"""

from __future__ import annotations

import numpy as np

from station.kinematics.errors import KinematicsError
from station.kinematics.robot_model import RobotModel


def link_constant(a_mm: float, d_mm: float, alpha_rad: float, beta_rad: float = 0.0) -> np.ndarray:
    """M = Tz(d) · Tx(a) · Rx(alpha) · Ry(beta) as a 4×4 transform."""
    ca, sa = np.cos(alpha_rad), np.sin(alpha_rad)
    cb, sb = np.cos(beta_rad), np.sin(beta_rad)
    return np.array(
        [
            [cb, 0.0, sb, a_mm],
            [sa * sb, ca, -sa * cb, 0.0],
            [-ca * sb, sa, ca * cb, d_mm],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def link_constants(model: RobotModel) -> np.ndarray:
    """The n constant link parts M_i stacked, (n, 4, 4)."""
    return np.stack(
        [
            link_constant(model.a_mm[i], model.d_mm[i], model.alpha_rad[i], model.beta_rad[i])
            for i in range(model.n_joints)
        ]
    )


def check_joint_batch(model: RobotModel, Q_rad: np.ndarray) -> np.ndarray:
    """Q as a float (N, n) array, or KinematicsError."""
    Q = np.asarray(Q_rad, dtype=float)
    if Q.ndim != 2 or Q.shape[1] != model.n_joints:
        raise KinematicsError(
            f"Q_rad: expected an N×{model.n_joints} array of joint angles, got shape {Q.shape}"
        )
    if not np.all(np.isfinite(Q)):
        bad = np.flatnonzero(~np.all(np.isfinite(Q), axis=1))
        raise KinematicsError(f"Q_rad: NaN or inf in row(s) {bad.tolist()}")
    return Q


# Gravity in the base frame (mm/s²): the model's base z axis points up.
GRAVITY_B_MM_S2 = np.array([0.0, 0.0, -9806.65])
# kg·mm²/s² per N·m
_NM = 1e6


def _rigid_chain(model: RobotModel, Q: np.ndarray, every_frame: bool) -> np.ndarray:
    """Top 3 rows of H_b_n (N, 3, 4) of the rigid chain at Q (N×n), or with `every_frame` of
    H_b_i for i = 0..n (N, n+1, 3, 4)."""
    M = link_constants(model)
    theta = Q + model.theta_offset_rad
    c, s = np.cos(theta), np.sin(theta)
    N = len(Q)
    # P holds the top 3 rows of the running product; right-multiplying by Rz mixes columns 0, 1.
    P = np.zeros((N, 3, 4))
    P[:, 0, 0] = P[:, 1, 1] = P[:, 2, 2] = 1.0
    frames = [P.copy()] if every_frame else []
    for i in range(model.n_joints):
        ci, si = c[:, i, None], s[:, i, None]
        col0 = P[:, :, 0].copy()
        P[:, :, 0] = ci * col0 + si * P[:, :, 1]  # in place: P is this loop's own array
        P[:, :, 1] = ci * P[:, :, 1] - si * col0
        P = P @ M[i]
        if every_frame:
            frames.append(P.copy())
    return np.stack(frames, axis=1) if every_frame else P


def gravity_torques_nm(model: RobotModel, Q_rad: np.ndarray) -> np.ndarray:
    """Gravity torque (N·m) about each joint axis of the rigid chain at Q (N×n) → (N, n).

    τ_i = z_{i-1} · Σ_{k≥i} (p_k − o_{i-1}) × m_k g, with p_k the centre of mass of link k.
    """
    Q = check_joint_batch(model, Q_rad)
    F = _rigid_chain(model, Q, every_frame=True)
    com_b = np.einsum("nkab,kb->nka", F[:, 1:, :, :3], model.link_com_mm) + F[:, 1:, :, 3]
    force = model.link_mass_kg[:, None] * GRAVITY_B_MM_S2  # (n, 3) kg·mm/s²
    tau = np.zeros((len(Q), model.n_joints))
    for i in range(model.n_joints):
        z, o = F[:, i, :, 2], F[:, i, :, 3]
        moment = np.cross(com_b[:, i:] - o[:, None], force[i:]).sum(axis=1)
        tau[:, i] = np.einsum("na,na->n", z, moment) / _NM
    return tau


def deflected_joints(model: RobotModel, Q_rad: np.ndarray) -> np.ndarray:
    """The joints the chain is at: with the angle harmonics Q' = Q + h(Q), under gravity
    Q' + c ⊙ τ(Q') (Q itself for a rigid model without harmonics)."""
    Q = check_joint_batch(model, Q_rad)
    if model.harmonic:
        Q = model.harmonic_joints(Q)
    if not model.compliant:
        return Q
    return Q + model.compliance_rad_per_nm * gravity_torques_nm(model, Q)


def fk_batch(
    model: RobotModel, Q_rad: np.ndarray, H_f_tool: np.ndarray | None = None
) -> np.ndarray:
    """H_b_f (or H_b_tool = H_b_f · H_f_tool) for every row of Q (N×n, rad) → (N, 4, 4), mm.

    A compliant model is evaluated at its deflected joints (`deflected_joints`)."""
    Q = deflected_joints(model, Q_rad)
    N = len(Q)
    out = np.zeros((N, 4, 4))
    out[:, :3, :] = _rigid_chain(model, Q, every_frame=False)
    out[:, 3, 3] = 1.0
    if H_f_tool is not None:
        out = out @ np.asarray(H_f_tool, dtype=float)
    return out
