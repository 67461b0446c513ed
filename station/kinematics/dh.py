"""DH link transforms and vectorised forward kinematics in numpy (mm, rad).

Link i: `A_i = Rz(q_i + theta_offset_i) · M_i` with the constant part
`M_i = Tz(d_i) · Tx(a_i) · Rx(alpha_i) · Ry(beta_i)`.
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


def fk_batch(
    model: RobotModel, Q_rad: np.ndarray, H_f_tool: np.ndarray | None = None
) -> np.ndarray:
    """H_b_f (or H_b_tool = H_b_f · H_f_tool) for every row of Q (N×n, rad) → (N, 4, 4), mm."""
    Q = check_joint_batch(model, Q_rad)
    M = link_constants(model)
    theta = Q + model.theta_offset_rad
    c, s = np.cos(theta), np.sin(theta)
    N = len(Q)
    # P holds the top 3 rows of the running product; right-multiplying by Rz mixes columns 0, 1.
    P = np.zeros((N, 3, 4))
    P[:, 0, 0] = P[:, 1, 1] = P[:, 2, 2] = 1.0
    for i in range(model.n_joints):
        ci, si = c[:, i, None], s[:, i, None]
        col0 = P[:, :, 0].copy()
        P[:, :, 0] = ci * col0 + si * P[:, :, 1]
        P[:, :, 1] = ci * P[:, :, 1] - si * col0
        P = P @ M[i]
    out = np.zeros((N, 4, 4))
    out[:, :3, :] = P
    out[:, 3, 3] = 1.0
    if H_f_tool is not None:
        out = out @ np.asarray(H_f_tool, dtype=float)
    return out
