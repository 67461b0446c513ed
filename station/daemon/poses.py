"""Sensor poses in W from a robot's active calibration record, per calibration method, and the
settled joint reading they are evaluated at."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from drivers.can_joints.assembler import JointVector
from drivers.can_joints.codec import SW_TARGET_REACHED
from drivers.can_joints.interface import JointReadout
from drivers.errors import DeviceTimeout
from station.calibration.errors import CalibrationError
from station.calibration.method2 import Method2Calibration

PoseSource = Callable[[int, np.ndarray], np.ndarray]
"""(posture number, joints read in rad, controller convention) -> H_w_s."""

KINEMATIC_METHODS = ("kinematic", "kinematic_compensated")


async def settled_joints(
    reader: JointReadout, t_in_position_s: float, timeout_s: float
) -> JointVector:
    """The first joint vector sampled at or after `t_in_position_s` (epoch s) with every drive
    reporting target reached: frames still queued from the move (or from before it) are skipped.
    Assumes the bus timestamps run on the station's clock (socketcan, the sim); DeviceTimeout
    after `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            raise DeviceTimeout(
                getattr(reader, "name", "joints"),
                f"no settled joint vector (all drives target reached, sampled after "
                f"{t_in_position_s:.3f}) within {timeout_s:g} s",
            )
        joints = await reader.next_joints(left)
        reached = all(sw & SW_TARGET_REACHED for sw in joints.statuswords)
        if reached and joints.t_sample_s >= t_in_position_s:
            return joints


def pose_source(robot: str, record: dict[str, Any]) -> PoseSource:
    """The H_w_s function of `robot` from a stored calibration record.

    Method 1 ("posture"): the pose stored for the posture number. Methods 2 and 2c
    ("kinematic", "kinematic_compensated"): H_w_b · FK(q) · H_f_s with the joints read at the
    posture, from the record's `Method2Calibration` (nominal or identified model).
    """
    method = record.get("method")
    if method == "posture":
        postures = record["robots"][robot]["postures"]

        def by_posture(posture: int, _q: np.ndarray) -> np.ndarray:
            try:
                return np.array(postures[str(posture)]["H_w_s"])
            except KeyError:
                raise CalibrationError(
                    f"{robot}: the active calibration (method 1) has no pose for posture "
                    f"{posture}; calibrate this posture"
                ) from None

        return by_posture
    if method in KINEMATIC_METHODS:
        try:
            data = record["robots"][robot]["calibration"]
        except KeyError:
            raise CalibrationError(
                f"{robot}: the active calibration ({method}) holds no robots.{robot}.calibration"
            ) from None
        cal = Method2Calibration.from_dict(data)

        def by_model(_posture: int, q_ctrl_rad: np.ndarray) -> np.ndarray:
            return cal.H_w_s(np.asarray(q_ctrl_rad, dtype=float))

        return by_model
    raise CalibrationError(f"{robot}: calibration method {method!r} cannot give sensor poses")
