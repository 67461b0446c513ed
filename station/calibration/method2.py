"""Global calibration method 2 (paper section 5, eq. 4): measurement through the robot model.

    p_w = H_w_b · H_b_f(q) · H_f_s · p_s

with q the joints read from the controller at the posture (converted by the model's controller
convention), H_b_f the model's forward kinematics — the nominal DH table (method 2) or the
identified one (method 2c; then H_w_b and H_f_s belong to that model's base and flange) — and
H_w_b = H_w_t · H_t_b. `Method2Calibration` is what the calibration store keeps per robot.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from station.calibration.errors import CalibrationError
from station.config import ConfigError
from station.geometry import GeometryError, check_transform, transform_points
from station.kinematics import RobotModel, RobotModelConfig, fk_batch

ModelKind = Literal["nominal", "identified"]
MODEL_KINDS: tuple[str, ...] = ("nominal", "identified")
SCHEMA_VERSION = 1


@dataclass(frozen=True, eq=False)
class Method2Calibration:
    """One robot's method-2 calibration: base in W, hand-eye, and the robot model they go with.

    `model_kind` says whether `model` is the nominal table (method 2) or identified (method 2c).
    `info` holds the figures of how it was obtained (JSON-ready; reports, counts), unused here.
    `covariance` (method 2c, optional: records made before it have none) is the block
    `station.calibration.covariance.method2c_covariance` builds, read by the uncertainty.
    """

    robot: str
    H_w_b: np.ndarray
    H_f_s: np.ndarray
    model: RobotModel
    model_kind: ModelKind
    info: dict[str, Any] | None = None
    covariance: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.model_kind not in MODEL_KINDS:
            raise CalibrationError(
                f"method-2 calibration {self.robot}: model_kind must be one of {MODEL_KINDS}, "
                f"got {self.model_kind!r}"
            )
        for name in ("H_w_b", "H_f_s"):
            try:
                H = check_transform(getattr(self, name), name).copy()
            except GeometryError as exc:
                raise CalibrationError(f"method-2 calibration {self.robot}: {exc}") from None
            H.setflags(write=False)
            object.__setattr__(self, name, H)

    def H_w_s(self, q_ctrl_rad: np.ndarray) -> np.ndarray:
        """Sensor pose(s) in W for joints read (controller convention, rad; (n,) or (N, n))."""
        Q = np.asarray(q_ctrl_rad, dtype=float)
        single = Q.ndim == 1
        Q = np.atleast_2d(Q)
        if Q.shape[1] != self.model.n_joints or not np.all(np.isfinite(Q)):
            raise CalibrationError(
                f"method 2 ({self.robot}): expected {self.model.n_joints} finite joint angles "
                f"per posture, got shape {np.asarray(q_ctrl_rad).shape}"
            )
        H = self.H_w_b @ fk_batch(self.model, self.model.joints_from_controller(Q)) @ self.H_f_s
        return H[0] if single else H

    def measure(self, q_ctrl_rad: np.ndarray, p_s_mm: np.ndarray) -> np.ndarray:
        """p_w (mm) of sensor point(s) p_s (mm, (3,) or (M, 3)) taken at one posture q."""
        q = np.asarray(q_ctrl_rad, dtype=float)
        if q.ndim != 1:
            raise CalibrationError("method 2 measure: q_ctrl_rad must be one posture (n,)")
        return transform_points(self.H_w_s(q), np.asarray(p_s_mm, dtype=float))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (mm; the model in its file form: mm and deg)."""
        out: dict[str, Any] = {
            "schema_version": SCHEMA_VERSION,
            "method": "method2",
            "robot": self.robot,
            "model_kind": self.model_kind,
            "H_w_b": self.H_w_b.tolist(),
            "H_f_s": self.H_f_s.tolist(),
            "model": self.model.to_config().model_dump(mode="json"),
        }
        if self.info is not None:
            out["info"] = self.info
        if self.covariance is not None:
            out["covariance"] = self.covariance
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Method2Calibration:
        """Inverse of `to_dict`; a missing or bad key raises CalibrationError naming it."""
        if not isinstance(data, dict):
            raise CalibrationError(f"method-2 calibration: expected a JSON object, got {data!r}")
        for key in ("schema_version", "robot", "model_kind", "H_w_b", "H_f_s", "model"):
            if key not in data:
                raise CalibrationError(f"method-2 calibration: missing key {key!r}")
        if data.get("method", "method2") != "method2":
            raise CalibrationError(
                f"method-2 calibration: method is {data['method']!r}, not 'method2'"
            )
        if data["schema_version"] != SCHEMA_VERSION:
            raise CalibrationError(
                f"method-2 calibration: schema_version {data['schema_version']!r} is not "
                f"{SCHEMA_VERSION}"
            )
        try:
            model = RobotModel.from_config(RobotModelConfig.model_validate(data["model"]))
        except (ConfigError, ValueError) as exc:
            raise CalibrationError(f"method-2 calibration: model: {exc}") from None
        matrices = {}
        for key in ("H_w_b", "H_f_s"):
            try:
                matrices[key] = np.array(data[key], dtype=float)
            except (TypeError, ValueError):
                raise CalibrationError(f"method-2 calibration: {key}: not a 4×4 matrix") from None
        return cls(
            robot=str(data["robot"]),
            H_w_b=matrices["H_w_b"],
            H_f_s=matrices["H_f_s"],
            model=model,
            model_kind=data["model_kind"],
            info=data.get("info"),
            covariance=data.get("covariance"),
        )
