"""Sensor poses in W from a robot's active calibration record, per calibration method."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from station.calibration.errors import CalibrationError

PoseSource = Callable[[int, np.ndarray], np.ndarray]
"""(posture number, joints read in rad, controller convention) -> H_w_s."""


def pose_source(robot: str, record: dict[str, Any]) -> PoseSource:
    """The H_w_s function of `robot` from a stored calibration record (posture method)."""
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
    raise CalibrationError(f"{robot}: calibration method {method!r} cannot give sensor poses")
