"""Thermal growth of a robot's links, pure (mm, °C, 1/K).

A link of length L at T grows to L · (1 + α (T − T0)) at T (linear expansion of its material,
α in 1/K). The chain's lengths are the DH a_i and d_i (and nothing else: the angles, the
base frame, the tool and the gravity compliance stay as they are). A model identified at T_cal
is brought to T by the factor `link_scale(α, T, T_cal)`; rotations are unchanged, so the flange
moves by (s − 1) times its position in the base frame.
"""

from __future__ import annotations

import math

from station.kinematics.errors import KinematicsError
from station.kinematics.robot_model import RobotModel

# Linear expansion coefficients a station may state (1/K) beyond this are not a metal.
MAX_EXPANSION_PER_C = 1e-4


def link_scale(expansion_per_c: float, t_c: float, t_cal_c: float) -> float:
    """(1 + α (T − T_ref)) / (1 + α (T_cal − T_ref)) to first order: 1 + α (T − T_cal)."""
    for name, v in (("expansion_per_c", expansion_per_c), ("t_c", t_c), ("t_cal_c", t_cal_c)):
        if not math.isfinite(v):
            raise KinematicsError(f"{name}: {v!r} is not a finite number")
    if not 0.0 <= expansion_per_c < MAX_EXPANSION_PER_C:
        raise KinematicsError(
            f"expansion_per_c: {expansion_per_c!r} is not in [0, {MAX_EXPANSION_PER_C:g}) 1/K"
        )
    return 1.0 + expansion_per_c * (t_c - t_cal_c)


def grown(model: RobotModel, scale: float) -> RobotModel:
    """The model with every link length (DH a_i, d_i) times `scale` (> 0)."""
    if not (math.isfinite(scale) and scale > 0.0):
        raise KinematicsError(f"scale: {scale!r} is not a positive finite number")
    return model.replace(a_mm=model.a_mm * scale, d_mm=model.d_mm * scale)
