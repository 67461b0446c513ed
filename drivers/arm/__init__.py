"""Portable measuring arm: interface, serial line protocol codec and the serial driver."""

from drivers.arm.interface import ArmIdentity, ButtonEvent, MeasuringArm, ProbeInfo, ProbePoint
from drivers.arm.protocol import ArmErrorCode
from drivers.arm.serial_arm import SerialArm, SerialArmConfig

__all__ = [
    "ArmErrorCode",
    "ArmIdentity",
    "ButtonEvent",
    "MeasuringArm",
    "ProbeInfo",
    "ProbePoint",
    "SerialArm",
    "SerialArmConfig",
]
