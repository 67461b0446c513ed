"""The real robot of the simulated cell: its true kinematics, outside the estimators' model class.

Link i: A_i = Rz(θ_i) · M_i · E_i, where M_i = Tz(d) Tx(a) Rx(α) is the nominal DH link, E_i a
small general 6-DOF error transform, and the link-side angle

    θ_i = q_i + θ0_i + δθ_i + TE_i(q_i) − b_i · s_i + c_i · ΔT + Δq_i(gravity)

with q_i the motor-side (encoder) angle in the model convention, θ0_i the nominal offset, δθ_i
the true zero offset, TE_i the transmission error (first and second harmonics of the joint
angle: gear and encoder eccentricity), b_i the backlash half-width and s_i = ±1 the direction
the joint last moved in (the link lags behind the motor), c_i the joint-zero drift per kelvin of
arm temperature above the reference, Δq_i = τ_i / k_i the joint compliance under gravity.

Beyond the joints: the L and U links bend as cantilever beams under their own weight and the
load beyond them (deflection F L³/3EI + w L⁴/8EI, end slope F L²/2EI + w L³/6EI: a law the
estimators' joint compliance does not contain), and every link length grows with the arm
temperature (α ΔT). The drawing's DH table and controller convention come from the world file's
`[robot_build]` (the sim's own copy: nothing here reads the station's robot model or uses
`station.kinematics`); mm, rad, kg, N inside.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_devices.world_config import RobotBuild, RobotTruth, WorldConfig
from station.geometry import compose, from_axis_angle, from_rpy, invert, rot_z

# kg·mm²/s² per N·m: torques below are computed from kg, mm and mm/s².
NM = 1e6
# kg·mm/s² per N.
NEWTON = 1e3
# The beams: (frame at the clamped end, frame at the free end, link whose mass is spread on it).
# L: the lower arm from joint 2 to joint 3 (a2); U: the forearm from joint 3's frame along d4.
BEAMS = ((1, 2, 1), (3, 4, 2))


def _link_constant(a_mm: float, d_mm: float, alpha_rad: float) -> np.ndarray:
    """M = Tz(d) · Tx(a) · Rx(α), 4×4."""
    ca, sa = np.cos(alpha_rad), np.sin(alpha_rad)
    return np.array(
        [[1.0, 0.0, 0.0, a_mm], [0.0, ca, -sa, 0.0], [0.0, sa, ca, d_mm], [0.0, 0.0, 0.0, 1.0]]
    )


@dataclass(frozen=True)
class TruthRobot:
    """True kinematics, transmission, compliance and thermal behaviour of one robot (mm, rad).

    Terms switched off in the world file have zero coefficients here.
    """

    name: str
    theta_offset_rad: np.ndarray  # (n,): the drawing's θ offsets
    controller_sign: np.ndarray  # (n,): q = sign · q_ctrl + offset
    controller_offset_rad: np.ndarray
    H_w_b: np.ndarray
    link_constants: np.ndarray  # (n, 4, 4): M_i · E_i at the reference temperature
    zero_offsets_rad: np.ndarray
    stiffness_nm_per_rad: np.ndarray  # inf where the joint compliance is switched off
    masses_kg: np.ndarray
    com_mm: np.ndarray  # (n, 3): centre of mass of link i in frame i
    gravity_b_mm_s2: np.ndarray  # gravity vector in the base frame
    transmission_rad: np.ndarray  # (n, 4): cos q, sin q, cos 2q, sin 2q amplitudes
    backlash_rad: np.ndarray  # (n,): half-width of the lost motion at the link
    beam_ei_n_mm2: np.ndarray  # (2,): bending stiffness of L and U (inf: rigid)
    expansion_per_c: float  # link growth per kelvin of arm temperature
    zero_drift_rad_per_c: np.ndarray  # (n,)

    @classmethod
    def from_config(
        cls,
        truth: RobotTruth,
        build: RobotBuild,
        world: WorldConfig,
        rng: np.random.Generator,
    ) -> TruthRobot:
        """The truth of one robot; `rng` (the robot's own stream) draws the per-joint terms
        whose magnitudes the world file gives (transmission harmonics, thermal zero drift)."""
        H_w_b = compose(truth.H_w_b_design.H, truth.H_w_b_error.H)
        n = len(build.a_mm)
        alpha = np.radians(build.alpha_deg)
        consts = []
        for i in range(n):
            M = _link_constant(build.a_mm[i], build.d_mm[i], alpha[i])
            e = truth.link_errors[i] if world.robot_terms.geometric_link_errors else (0.0,) * 6
            consts.append(M @ from_rpy(*np.radians(e[3:]), e[:3]))
        # Always draw in the same order, so that a switch leaves the other terms' values alone.
        te = world.transmission_error
        harmonics = rng.normal(0.0, 1.0, (n, 4)) * np.radians(
            [
                te.first_harmonic_sigma_deg,
                te.first_harmonic_sigma_deg,
                te.second_harmonic_sigma_deg,
                te.second_harmonic_sigma_deg,
            ]
        )
        th = world.thermal
        drift = rng.normal(0.0, np.radians(th.zero_drift_sigma_deg_per_c), n)
        terms = world.robot_terms
        stiffness = 1e3 * np.array(truth.stiffness_knm_per_rad)
        g_w = np.array([0.0, 0.0, -world.gravity_mm_s2])
        return cls(
            name=truth.name,
            theta_offset_rad=np.radians(build.theta_offset_deg),
            controller_sign=np.array(build.controller_sign, float),
            controller_offset_rad=np.radians(build.controller_offset_deg),
            H_w_b=H_w_b,
            link_constants=np.stack(consts),
            zero_offsets_rad=np.radians(truth.joint_zero_offsets_deg),
            stiffness_nm_per_rad=stiffness
            if terms.gravity_joint_compliance
            else np.full(n, np.inf),
            masses_kg=np.array(truth.link_masses_kg),
            com_mm=np.array(truth.link_com_mm),
            gravity_b_mm_s2=invert(H_w_b)[:3, :3] @ g_w,
            transmission_rad=harmonics if te.enabled else np.zeros((n, 4)),
            backlash_rad=(
                np.radians(world.backlash.half_width_deg) if world.backlash.enabled else np.zeros(n)
            ),
            beam_ei_n_mm2=(
                np.array([world.link_bending.ei_l_n_mm2, world.link_bending.ei_u_n_mm2])
                if world.link_bending.enabled
                else np.full(2, np.inf)
            ),
            expansion_per_c=th.expansion_per_c if th.enabled else 0.0,
            zero_drift_rad_per_c=drift if th.enabled else np.zeros(n),
        )

    def joints_from_controller(self, q_ctrl_rad: np.ndarray) -> np.ndarray:
        """Model-convention joint angles (rad) from the controller's."""
        return self.controller_sign * np.asarray(q_ctrl_rad, float) + self.controller_offset_rad

    def joints_to_controller(self, q_rad: np.ndarray) -> np.ndarray:
        """Controller joint angles (rad) from the model convention's."""
        return self.controller_sign * (np.asarray(q_rad, float) - self.controller_offset_rad)

    def frames(self, q_rad: np.ndarray, delta_t_c: float = 0.0) -> np.ndarray:
        """H_b_i, i = 0..n (0 the base, n the flange) at link angles q (offsets and zero errors
        added here), links grown by the temperature rise `delta_t_c`: (n+1, 4, 4). Rigid links."""
        out = [np.eye(4)]
        theta = np.asarray(q_rad, float) + self.theta_offset_rad + self.zero_offsets_rad
        grow = 1.0 + self.expansion_per_c * delta_t_c
        for i, M in enumerate(self.link_constants):
            Rz = np.eye(4)
            Rz[:3, :3] = rot_z(theta[i])
            Mt = M.copy()
            Mt[:3, 3] *= grow
            out.append(out[-1] @ Rz @ Mt)
        return np.stack(out)

    def flange_points_w_mm(self, q_rad: np.ndarray, delta_t_c: float = 0.0) -> np.ndarray:
        """Flange origins in W (N, 3) at N link-angle vectors (N, n), as `frames` puts them
        (rigid links, all N at once): where a robot is along a path, within a tenth of a mm."""
        q = np.atleast_2d(np.asarray(q_rad, float))
        theta = q + self.theta_offset_rad + self.zero_offsets_rad
        grow = 1.0 + self.expansion_per_c * delta_t_c
        H = np.broadcast_to(self.H_w_b, (len(q), 4, 4)).copy()
        c, s = np.cos(theta), np.sin(theta)
        for i, M in enumerate(self.link_constants):
            Rz = np.zeros((len(q), 4, 4))
            Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1] = c[:, i], -s[:, i], s[:, i], c[:, i]
            Rz[:, 2, 2] = Rz[:, 3, 3] = 1.0
            Mt = M.copy()
            Mt[:3, 3] *= grow
            H = H @ Rz @ Mt
        return H[:, :3, 3]

    def transmission_error_rad(self, q_rad: np.ndarray) -> np.ndarray:
        """TE_i(q_i): link angle minus what the motor-side encoder implies (rad)."""
        q = np.asarray(q_rad, float)
        c = self.transmission_rad
        return (
            c[:, 0] * np.cos(q)
            + c[:, 1] * np.sin(q)
            + c[:, 2] * np.cos(2 * q)
            + (c[:, 3] * np.sin(2 * q))
        )

    def link_angles_rad(
        self, q_motor_rad: np.ndarray, approach: np.ndarray, delta_t_c: float = 0.0
    ) -> np.ndarray:
        """Link-side angles (before gravity) at motor-side angles q, approach directions ±1."""
        q = np.asarray(q_motor_rad, float)
        return (
            q
            + self.transmission_error_rad(q)
            - self.backlash_rad * np.asarray(approach, float)
            + self.zero_drift_rad_per_c * delta_t_c
        )

    def gravity_deflection_rad(self, q_rad: np.ndarray) -> np.ndarray:
        """Joint deflection Δq (rad) under gravity at link angles q."""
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

    def bent_frames(self, H: np.ndarray) -> np.ndarray:
        """The frames H (n+1, 4, 4, rigid links) with the L and U beams bent under gravity.

        Each beam is clamped at its first frame's origin; loads from the rigid frames (first
        order): the weight of every link beyond as a point load at the free end, the beam's own
        link weight spread along it.
        """
        out = H.copy()
        g = self.gravity_b_mm_s2 / NEWTON  # N per kg
        # The U beam first, in the rigid frames; then L, which carries U with it.
        for (a, b, own), ei in reversed(list(zip(BEAMS, self.beam_ei_n_mm2, strict=True))):
            if not np.isfinite(ei):
                continue
            A, B = H[a][:3, 3], H[b][:3, 3]
            span = B - A
            length = float(np.linalg.norm(span))
            u = span / length
            F = self.masses_kg[own + 1 :].sum() * g
            w = self.masses_kg[own] * g / length
            F_perp, w_perp = F - (F @ u) * u, w - (w @ u) * u
            deflection = F_perp * length**3 / (3 * ei) + w_perp * length**4 / (8 * ei)
            slope = np.cross(u, F_perp) * length**2 / (2 * ei) + np.cross(u, w_perp) * (
                length**3 / (6 * ei)
            )
            D = from_axis_angle(slope)
            D[:3, 3] = B + deflection - D[:3, :3] @ B
            out[b:] = D @ out[b:]
        return out

    def H_b_f(self, q_motor_rad: np.ndarray, approach: np.ndarray, delta_t_c: float) -> np.ndarray:
        """True H_b_f at motor-side angles q (model convention), every truth term included."""
        q = self.link_angles_rad(q_motor_rad, approach, delta_t_c)
        H = self.frames(q + self.gravity_deflection_rad(q), delta_t_c)
        return self.bent_frames(H)[-1]

    def H_w_f(self, q_motor_rad: np.ndarray, approach: np.ndarray, delta_t_c: float) -> np.ndarray:
        """True flange pose in W."""
        return self.H_w_b @ self.H_b_f(q_motor_rad, approach, delta_t_c)
