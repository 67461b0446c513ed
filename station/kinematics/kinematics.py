"""Forward kinematics and Jacobians of a `RobotModel` on Pinocchio (mm, rad).

The Pinocchio model has one revolute-Z joint per DH row. Joint k's placement in its parent is
`M_{k-1} · Rz(theta_offset_k)` (M_0 = identity), so the joint variable is the model joint angle
q_k and the theta offsets are folded into the placements; the `flange` frame sits on the last
joint at M_n. Lengths stay in mm, so Pinocchio's translations and linear velocities are in mm.
A compliant model's FK, and one with joint-angle harmonics, is taken at its deflected joints
(`dh.deflected_joints`); its Jacobian is the rigid chain's (the deflection changes it by parts
in 10⁴, the harmonics, a few thousandths of a degree, by parts in 10⁴ too).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from station.kinematics.dh import deflected_joints, fk_batch, link_constants
from station.kinematics.errors import KinematicsError
from station.kinematics.robot_model import RobotModel

FLANGE_FRAME = "flange"


def build_pinocchio_model(model: RobotModel) -> pin.Model:
    """A Pinocchio model of the DH chain with a `flange` operational frame."""
    M = link_constants(model)
    pm = pin.Model()
    pm.name = model.name
    parent = 0
    before = np.eye(4)
    for k in range(model.n_joints):
        c, s = np.cos(model.theta_offset_rad[k]), np.sin(model.theta_offset_rad[k])
        Rz = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
        parent = pm.addJoint(
            parent,
            pin.JointModelRZ(),
            pin.SE3(before @ Rz),
            model.joint_names[k],
            max_effort=np.array([np.inf]),
            max_velocity=np.array([np.inf]),
            min_config=np.array([model.q_min_rad[k]]),
            max_config=np.array([model.q_max_rad[k]]),
        )
        before = M[k]
    pm.addFrame(pin.Frame(FLANGE_FRAME, parent, 0, pin.SE3(before), pin.FrameType.OP_FRAME))
    return pm


class RobotKinematics:
    """FK, batch FK and Jacobians of one robot model.

    Holds one Pinocchio Data buffer: use one instance per thread.
    """

    def __init__(self, model: RobotModel) -> None:
        self.model = model
        self.pin_model = build_pinocchio_model(model)
        self._data = self.pin_model.createData()
        self._flange_id = self.pin_model.getFrameId(FLANGE_FRAME)
        self._n = model.n_joints

    def fk(self, q_rad: np.ndarray) -> np.ndarray:
        """H_b_f(q): flange pose in the base frame (4×4, mm) for model joint angles q (rad)."""
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (self._n,):
            self.model.check_joints(q_rad)  # raises with the details
        if self.model.compliant or self.model.harmonic:
            q = deflected_joints(self.model, q[None])[0]
        pin.forwardKinematics(self.pin_model, self._data, q)
        return pin.updateFramePlacement(self.pin_model, self._data, self._flange_id).homogeneous

    def fk_tool(self, q_rad: np.ndarray, H_f_tool: np.ndarray | None = None) -> np.ndarray:
        """H_b_tool(q) = H_b_f(q) · H_f_tool; `H_f_tool` None: the model's tool (mm)."""
        tool = self.model.tool if H_f_tool is None else np.asarray(H_f_tool, dtype=float)
        return self.fk(q_rad) @ tool

    def fk_batch(self, Q_rad: np.ndarray, H_f_tool: np.ndarray | None = None) -> np.ndarray:
        """H_b_f for every row of Q (N×n, rad) → (N, 4, 4); with H_f_tool, H_b_tool instead."""
        return fk_batch(self.model, Q_rad, H_f_tool)

    def jacobian(self, q_rad: np.ndarray, H_f_tool: np.ndarray | None = None) -> np.ndarray:
        """6×n Jacobian of the tool frame: rows (v_x, v_y, v_z in mm/rad, ω in rad/rad).

        Velocities are expressed in the base frame (LOCAL_WORLD_ALIGNED) at the tool origin;
        `H_f_tool` None: the model's tool.
        """
        q = self.model.check_joints(q_rad)
        J = pin.computeFrameJacobian(
            self.pin_model, self._data, q, self._flange_id, pin.LOCAL_WORLD_ALIGNED
        )
        tool = self.model.tool if H_f_tool is None else np.asarray(H_f_tool, dtype=float)
        R_b_f = self._data.oMf[self._flange_id].rotation
        r = R_b_f @ tool[:3, 3]  # flange origin → tool origin, base axes
        if np.any(r):
            # v_tool = v_flange + ω × r  ⇒  J_v += −[r]× J_ω
            J = J.copy()
            J[:3] += np.cross(J[3:].T, r).T
        return J


def require_kinematics(robot: RobotKinematics | RobotModel) -> RobotKinematics:
    """A RobotKinematics for `robot` (built when given a bare RobotModel)."""
    if isinstance(robot, RobotKinematics):
        return robot
    if isinstance(robot, RobotModel):
        return RobotKinematics(robot)
    raise KinematicsError(f"expected a RobotModel or RobotKinematics, got {type(robot).__name__}")
