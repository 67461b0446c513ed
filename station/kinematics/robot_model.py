"""`RobotModel`: a serial robot's kinematic parameters in code units (mm, rad).

Link i maps frame i into frame i-1:
`A_i(q_i) = Rz(q_i + theta_offset_i) · Tz(d_i) · Tx(a_i) · Rx(alpha_i) · Ry(beta_i)`;
`H_b_f(q) = A_1 · … · A_n` (base b = frame 0, flange f = frame n). beta = 0 is standard DH.
A model with gravity compliance evaluates its chain at q + Δq(q) (see `station.kinematics.dh`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np

from station.geometry import check_transform, from_rpy, to_rpy
from station.kinematics.errors import KinematicsError
from station.kinematics.model_config import (
    JointConfig,
    RobotModelConfig,
    RobotSection,
    ToolConfig,
    load_robot_config,
    save_robot_config,
)

_ARRAYS = (
    "a_mm",
    "d_mm",
    "alpha_rad",
    "theta_offset_rad",
    "beta_rad",
    "q_min_rad",
    "q_max_rad",
    "controller_sign",
    "controller_offset_rad",
    "link_mass_kg",
    "compliance_rad_per_nm",
)


@dataclass(frozen=True, eq=False)
class RobotModel:
    """Kinematic parameters, one entry per joint (arrays of shape (n,), read-only).

    `H_f_tool` is the flange-to-tool transform (None: no tool, the tool frame is the flange).
    Gravity compliance: `link_mass_kg` (n,) and `link_com_mm` (n, 3, in frame i) are the nominal
    mass model, `compliance_rad_per_nm` (n,) the joints' compliance (zero: rigid), and
    `identify_compliance` (n,) the joints whose compliance the identification estimates.
    Joint-angle harmonics: `harmonics_rad` (n, 4) the amplitudes (c1, s1, c2, s2) of
    h_i(q) = c1 cos q + s1 sin q + c2 cos 2q + s2 sin 2q added to each joint angle (zero: none),
    `identify_harmonics` (n,) the joints whose harmonics the identification estimates.
    """

    name: str
    joint_names: tuple[str, ...]
    a_mm: np.ndarray
    d_mm: np.ndarray
    alpha_rad: np.ndarray
    theta_offset_rad: np.ndarray
    beta_rad: np.ndarray
    q_min_rad: np.ndarray
    q_max_rad: np.ndarray
    controller_sign: np.ndarray
    controller_offset_rad: np.ndarray
    H_f_tool: np.ndarray | None = None
    description: str = ""
    link_mass_kg: np.ndarray = None  # type: ignore[assignment]  # None: zeros (__post_init__)
    link_com_mm: np.ndarray = None  # type: ignore[assignment]  # None: zeros (__post_init__)
    compliance_rad_per_nm: np.ndarray = None  # type: ignore[assignment]  # None: zeros (__post_init__)
    identify_compliance: tuple[bool, ...] = ()
    harmonics_rad: np.ndarray = None  # type: ignore[assignment]  # None: zeros (__post_init__)
    identify_harmonics: tuple[bool, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        if n < 1:
            raise KinematicsError(f"robot {self.name}: needs at least one joint")
        h = np.zeros((n, 4)) if self.harmonics_rad is None else np.array(self.harmonics_rad, float)
        if h.shape != (n, 4) or not np.all(np.isfinite(h)):
            raise KinematicsError(
                f"robot {self.name}: harmonics_rad: expected {n}×4 finite numbers"
            )
        h.setflags(write=False)
        object.__setattr__(self, "harmonics_rad", h)
        hflags = tuple(bool(v) for v in self.identify_harmonics) or (False,) * n
        if len(hflags) != n:
            raise KinematicsError(f"robot {self.name}: identify_harmonics: expected {n} flags")
        object.__setattr__(self, "identify_harmonics", hflags)
        for field in ("link_mass_kg", "compliance_rad_per_nm"):
            if getattr(self, field) is None:
                object.__setattr__(self, field, np.zeros(n))
        com = np.zeros((n, 3)) if self.link_com_mm is None else np.array(self.link_com_mm, float)
        if com.shape != (n, 3) or not np.all(np.isfinite(com)):
            raise KinematicsError(f"robot {self.name}: link_com_mm: expected {n}×3 finite numbers")
        com.setflags(write=False)
        object.__setattr__(self, "link_com_mm", com)
        flags = tuple(bool(v) for v in self.identify_compliance) or (False,) * n
        if len(flags) != n:
            raise KinematicsError(f"robot {self.name}: identify_compliance: expected {n} flags")
        object.__setattr__(self, "identify_compliance", flags)
        for field in _ARRAYS:
            arr = np.array(getattr(self, field), dtype=float).reshape(-1)
            if arr.shape != (n,) or not np.all(np.isfinite(arr)):
                raise KinematicsError(
                    f"robot {self.name}: {field}: expected {n} finite numbers, got {arr.tolist()}"
                )
            arr.setflags(write=False)
            object.__setattr__(self, field, arr)
        if np.any(self.q_min_rad >= self.q_max_rad):
            bad = [self.joint_names[i] for i in np.flatnonzero(self.q_min_rad >= self.q_max_rad)]
            raise KinematicsError(f"robot {self.name}: joint limits min >= max for {bad}")
        if not np.all(np.abs(self.controller_sign) == 1.0):
            raise KinematicsError(f"robot {self.name}: controller_sign must be +1 or -1")
        if self.H_f_tool is not None:
            H = check_transform(self.H_f_tool, "H_f_tool").copy()
            H.setflags(write=False)
            object.__setattr__(self, "H_f_tool", H)
        object.__setattr__(self, "_compliant", bool(np.any(self.compliance_rad_per_nm)))
        object.__setattr__(self, "_harmonic", bool(np.any(self.harmonics_rad)))

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def compliant(self) -> bool:
        """True when some joint deflects under gravity (non-zero compliance)."""
        return self._compliant  # type: ignore[attr-defined]  # set in __post_init__

    @property
    def harmonic(self) -> bool:
        """True when some joint has a non-zero angle harmonic."""
        return self._harmonic  # type: ignore[attr-defined]  # set in __post_init__

    def harmonic_joints(self, Q_rad: np.ndarray) -> np.ndarray:
        """Q + h(Q): the joints (…, n, rad) with each joint's angle harmonics added."""
        Q = np.asarray(Q_rad, dtype=float)
        h = self.harmonics_rad
        return (
            Q
            + (h[:, 0] * np.cos(Q) + h[:, 1] * np.sin(Q) + h[:, 2] * np.cos(2 * Q))
            + h[:, 3] * np.sin(2 * Q)
        )

    @property
    def tool(self) -> np.ndarray:
        """H_f_tool, identity when the model has no tool."""
        return np.eye(4) if self.H_f_tool is None else self.H_f_tool.copy()

    def replace(self, **changes: Any) -> RobotModel:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def check_joints(self, q_rad: np.ndarray, name: str = "q_rad") -> np.ndarray:
        """q as a float (n,) array, or KinematicsError naming `name`."""
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (self.n_joints,) or not np.all(np.isfinite(q)):
            raise KinematicsError(
                f"{name}: expected {self.n_joints} finite joint angles, got {np.asarray(q_rad)!r}"
            )
        return q

    def within_limits(self, q_rad: np.ndarray, tol_rad: float = 1e-9) -> np.ndarray:
        """Per joint (bool array): lies within [min, max] (…, n)."""
        q = np.asarray(q_rad, dtype=float)
        return (q >= self.q_min_rad - tol_rad) & (q <= self.q_max_rad + tol_rad)

    def joints_from_controller(self, q_ctrl_rad: np.ndarray) -> np.ndarray:
        """Model joint angles q = sign·q_ctrl + offset (rad, works on (…, n) arrays)."""
        return self.controller_sign * np.asarray(q_ctrl_rad, dtype=float) + (
            self.controller_offset_rad
        )

    def joints_to_controller(self, q_rad: np.ndarray) -> np.ndarray:
        """Controller joint angles q_ctrl = sign·(q − offset) (rad, (…, n) arrays)."""
        return self.controller_sign * (np.asarray(q_rad, dtype=float) - self.controller_offset_rad)

    @classmethod
    def from_config(cls, config: RobotModelConfig) -> RobotModel:
        """Model from a validated config (deg → rad)."""
        joints = config.joints

        def col(field: str) -> np.ndarray:
            return np.array([getattr(j, field) for j in joints], dtype=float)

        tool = None
        if config.tool is not None:
            roll, pitch, yaw = np.radians(config.tool.rpy_deg)
            tool = from_rpy(roll, pitch, yaw, np.array(config.tool.xyz_mm))
        return cls(
            name=config.robot.name,
            description=config.robot.description,
            joint_names=tuple(j.name for j in joints),
            a_mm=col("a_mm"),
            d_mm=col("d_mm"),
            alpha_rad=np.radians(col("alpha_deg")),
            theta_offset_rad=np.radians(col("theta_offset_deg")),
            beta_rad=np.radians(col("beta_deg")),
            q_min_rad=np.radians(col("min_deg")),
            q_max_rad=np.radians(col("max_deg")),
            controller_sign=col("controller_sign"),
            controller_offset_rad=np.radians(col("controller_offset_deg")),
            H_f_tool=tool,
            link_mass_kg=col("mass_kg"),
            link_com_mm=np.array([j.com_mm for j in joints], dtype=float),
            compliance_rad_per_nm=1e-6 * col("compliance_urad_per_nm"),
            identify_compliance=tuple(j.identify_compliance for j in joints),
            harmonics_rad=np.radians([j.harmonics_deg for j in joints]),
            identify_harmonics=tuple(j.identify_harmonics for j in joints),
        )

    def to_config(self) -> RobotModelConfig:
        """Config of this model (rad → deg), ready to be saved."""
        joints = [
            JointConfig(
                name=self.joint_names[i],
                a_mm=float(self.a_mm[i]),
                d_mm=float(self.d_mm[i]),
                alpha_deg=float(np.degrees(self.alpha_rad[i])),
                theta_offset_deg=float(np.degrees(self.theta_offset_rad[i])),
                beta_deg=float(np.degrees(self.beta_rad[i])),
                min_deg=float(np.degrees(self.q_min_rad[i])),
                max_deg=float(np.degrees(self.q_max_rad[i])),
                controller_sign=cast(Literal[1, -1], int(self.controller_sign[i])),
                controller_offset_deg=float(np.degrees(self.controller_offset_rad[i])),
                mass_kg=float(self.link_mass_kg[i]),
                com_mm=cast(
                    tuple[float, float, float], tuple(float(v) for v in self.link_com_mm[i])
                ),
                compliance_urad_per_nm=float(1e6 * self.compliance_rad_per_nm[i]),
                identify_compliance=self.identify_compliance[i],
                harmonics_deg=cast(
                    tuple[float, float, float, float],
                    tuple(float(v) for v in np.degrees(self.harmonics_rad[i])),
                ),
                identify_harmonics=self.identify_harmonics[i],
            )
            for i in range(self.n_joints)
        ]
        tool = None
        if self.H_f_tool is not None:
            roll, pitch, yaw, t = to_rpy(self.H_f_tool)
            tool = ToolConfig(
                xyz_mm=cast(tuple[float, float, float], tuple(float(v) for v in t)),
                rpy_deg=cast(
                    tuple[float, float, float],
                    tuple(float(v) for v in np.degrees([roll, pitch, yaw])),
                ),
            )
        return RobotModelConfig(
            robot=RobotSection(name=self.name, description=self.description),
            joints=joints,
            tool=tool,
        )


def load_robot_model(path: str | Path) -> RobotModel:
    """Load a robot model file (`.toml` or `.json`); bad content raises ConfigError."""
    return RobotModel.from_config(load_robot_config(path))


def save_robot_model(model: RobotModel, path: str | Path, header: str = "") -> None:
    """Write a robot model file (`.json` → JSON, else TOML with `header` as comments)."""
    save_robot_config(model.to_config(), path, header)
