"""Line PLC handshake over Modbus TCP."""

from drivers.plc.client import ModbusLinePlc, PlcConfig
from drivers.plc.interface import LinePlc
from drivers.plc.registers import CellTemperatures, LineStatus, Result, StationState

__all__ = [
    "CellTemperatures",
    "LinePlc",
    "LineStatus",
    "ModbusLinePlc",
    "PlcConfig",
    "Result",
    "StationState",
]
