"""Robot kinematics: DH models as config, Pinocchio FK/Jacobians, IK, kinematic identification.

Units: mm and rad in code, mm and deg in files. Joint angles are in the model convention
(`RobotModel.joints_from_controller` converts what the controller reports).
"""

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
from station.kinematics.identification import (
    FixedParameter,
    IdentificationReport,
    IdentificationResult,
    ParameterEstimate,
    identify,
    predict_smr_points,
    select_parameters,
)
from station.kinematics.ik import IKSolution, ik
from station.kinematics.kinematics import FLANGE_FRAME, RobotKinematics, build_pinocchio_model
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
