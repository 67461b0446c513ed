"""The real robot of the simulated cell: general link errors and gravity compliance.

Link i: A_i = Rz(q_i + θ_i + δθ_i) · M_i · E_i, where M_i = Tz(d) Tx(a) Rx(α) is the nominal DH
link, δθ_i the true joint zero offset and E_i a small general 6-DOF error transform (so the truth
is not restricted to the parameters an identification estimates). Gravity bends the joints:
Δq_i = τ_i / k_i with τ_i the gravity torque of the links beyond joint i about its axis.
Joint angles here are in the model convention (rad); the controller convention is the nominal
model's (`RobotModel.joints_from_controller`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_devices.world_config import RobotTruth
from station.geometry import compose, from_rpy, invert, rot_z
from station.kinematics.dh import link_constant
from station.kinematics.robot_model import RobotModel

# kg·mm²/s² per N·m: torques below are computed from kg, mm and mm/s².
NM = 1e6


@dataclass(frozen=True)
class TruthRobot:
    """True kinematics and compliance of one robot (mm, rad)."""

    name: str
    nominal: RobotModel
    H_w_b: np.ndarray
    link_constants: np.ndarray  # (n, 4, 4): M_i · E_i
    zero_offsets_rad: np.ndarray
    stiffness_nm_per_rad: np.ndarray
    masses_kg: np.ndarray
    com_mm: np.ndarray  # (n, 3): centre of mass of link i in frame i
    gravity_b_mm_s2: np.ndarray  # gravity vector in the base frame

    @classmethod
    def from_config(
        cls, truth: RobotTruth, nominal: RobotModel, gravity_mm_s2: float
    ) -> TruthRobot:
        H_w_b = compose(truth.H_w_b_design.H, truth.H_w_b_error.H)
        consts = []
        for i, e in enumerate(truth.link_errors):
            M = link_constant(nominal.a_mm[i], nominal.d_mm[i], nominal.alpha_rad[i])
            E = from_rpy(*np.radians(e[3:]), e[:3])
            consts.append(M @ E)
        g_w = np.array([0.0, 0.0, -gravity_mm_s2])
        return cls(
            name=truth.name,
            nominal=nominal,
            H_w_b=H_w_b,
            link_constants=np.stack(consts),
            zero_offsets_rad=np.radians(truth.joint_zero_offsets_deg),
            stiffness_nm_per_rad=1e3 * np.array(truth.stiffness_knm_per_rad),
            masses_kg=np.array(truth.link_masses_kg),
            com_mm=np.array(truth.link_com_mm),
            gravity_b_mm_s2=invert(H_w_b)[:3, :3] @ g_w,
        )

    def frames(self, q_rad: np.ndarray) -> np.ndarray:
        """H_b_i, i = 0..n (0 the base, n the flange) at link angles q: (n+1, 4, 4)."""
        out = [np.eye(4)]
        theta = np.asarray(q_rad, float) + self.nominal.theta_offset_rad + self.zero_offsets_rad
        for i, M in enumerate(self.link_constants):
            Rz = np.eye(4)
            Rz[:3, :3] = rot_z(theta[i])
            out.append(out[-1] @ Rz @ M)
        return np.stack(out)

    def gravity_deflection_rad(self, q_rad: np.ndarray) -> np.ndarray:
        """Joint deflection Δq (rad) under gravity at joint angles q."""
        H = self.frames(q_rad)
        masses_b = np.array(
            [H[i + 1][:3, :3] @ c + H[i + 1][:3, 3] for i, c in enumerate(self.com_mm)]
        )
        forces = self.masses_kg[:, None] * self.gravity_b_mm_s2  # kg·mm/s²
        tau = np.zeros(len(q_rad))
        for i in range(len(q_rad)):
            z, o = H[i][:3, 2], H[i][:3, 3]  # joint i+1 turns about z of frame i
            moments = np.cross(masses_b[i:] - o, forces[i:])
            tau[i] = z @ moments.sum(axis=0)
        return tau / (self.stiffness_nm_per_rad * NM)

    def H_b_f(self, q_rad: np.ndarray) -> np.ndarray:
        """True H_b_f at link-side joint angles q, gravity deflection included."""
        q = np.asarray(q_rad, float)
        return self.frames(q + self.gravity_deflection_rad(q))[-1]

    def H_w_f(self, q_rad: np.ndarray) -> np.ndarray:
        """True flange pose in W."""
        return self.H_w_b @ self.H_b_f(q_rad)
