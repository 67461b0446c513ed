"""Robot motion (posture select, start, status) over Modbus TCP."""

from drivers.robot_motion.client import ModbusRobotMotion, RobotMotionConfig
from drivers.robot_motion.interface import RobotMotion
from drivers.robot_motion.registers import RobotState, RobotStatus

__all__ = ["ModbusRobotMotion", "RobotMotion", "RobotMotionConfig", "RobotState", "RobotStatus"]
