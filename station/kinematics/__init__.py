"""Robot kinematics: DH models as config, Pinocchio FK/Jacobians, IK, kinematic identification.

Units: mm and rad in code, mm and deg in files. Joint angles are in the model convention
(`RobotModel.joints_from_controller` converts what the controller reports).

Pinocchio (FK/Jacobians, IK) and scipy.optimize (identification) are imported on first use of
the names that need them (`_LAZY`): the daemon's cycle needs only the numpy DH chain, and the two
add some 90 MB to its memory.
"""

import importlib
from typing import Any

from station.kinematics.dh import fk_batch, link_constant
from station.kinematics.errors import (
    IdentificationError,
    IKError,
    InsufficientDataError,
    JointLimitError,
    KinematicsError,
    MeasurementFileError,
    NoConvergenceError,
    UnidentifiableError,
    UnreachableError,
)
from station.kinematics.measurements import (
    format_measurements,
    measurement_columns,
    parse_measurements,
    read_measurements,
)
from station.kinematics.model_config import (
    JointConfig,
    RobotModelConfig,
    ToolConfig,
    load_robot_config,
    robot_config_to_toml,
    save_robot_config,
)
from station.kinematics.robot_model import RobotModel, load_robot_model, save_robot_model

__all__ = [
    "FLANGE_FRAME",
    "FixedParameter",
    "IKError",
    "IKSolution",
    "IdentificationError",
    "IdentificationReport",
    "IdentificationResult",
    "InsufficientDataError",
    "JointConfig",
    "JointLimitError",
    "KinematicsError",
    "MeasurementFileError",
    "NoConvergenceError",
    "ParameterEstimate",
    "RobotKinematics",
    "RobotModel",
    "RobotModelConfig",
    "ToolConfig",
    "UnidentifiableError",
    "UnreachableError",
    "build_pinocchio_model",
    "fk_batch",
    "format_measurements",
    "identify",
    "ik",
    "link_constant",
    "load_robot_config",
    "load_robot_model",
    "measurement_columns",
    "parse_measurements",
    "predict_smr_points",
    "read_measurements",
    "robot_config_to_toml",
    "save_robot_config",
    "save_robot_model",
    "select_parameters",
]

_LAZY = {
    **dict.fromkeys(
        (
            "FixedParameter",
            "IdentificationReport",
            "IdentificationResult",
            "ParameterEstimate",
            "identify",
            "predict_smr_points",
            "select_parameters",
        ),
        "station.kinematics.identification",
    ),
    **dict.fromkeys(("IKSolution", "ik"), "station.kinematics.inverse"),
    **dict.fromkeys(
        ("FLANGE_FRAME", "RobotKinematics", "build_pinocchio_model"),
        "station.kinematics.kinematics",
    ),
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'station.kinematics' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
