"""Build the drivers of a station from its config: real or simulated by config only.

An entry that names an `endpoint` takes its transport from the endpoints file the simulated
cell writes; an entry with transport fields is a real device. Nothing here knows the simulator.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers.arm.serial_arm import SerialArm, SerialArmConfig
from drivers.base import LinkConfig
from drivers.camera.interface import Camera
from drivers.camera.network_camera import NetworkCamera, NetworkCameraConfig
from drivers.camera.opencv_camera import OpenCVCamera, OpenCVCameraConfig
from drivers.can_joints.reader import CanJointConfig, CanJointReader
from drivers.modbus_tcp import ModbusTcpConfig
from drivers.plc.client import ModbusLinePlc, PlcConfig
from drivers.robot_motion.client import ModbusRobotMotion, RobotMotionConfig
from drivers.serial_line.device import SerialPortConfig
from drivers.tracker.serial_tracker import SerialTracker, SerialTrackerConfig
from station.config import ConfigError, DeviceEntry, StationConfig


@dataclass
class RobotDrivers:
    motion: ModbusRobotMotion
    joints: CanJointReader
    camera: Camera


@dataclass
class StationDrivers:
    """Every driver of the station, by role."""

    tracker: SerialTracker
    arm: SerialArm
    plc: ModbusLinePlc
    robots: dict[str, RobotDrivers] = field(default_factory=dict)

    def all(self) -> list[Any]:
        out: list[Any] = [self.tracker, self.arm, self.plc]
        for r in self.robots.values():
            out += [r.motion, r.joints, r.camera]
        return out


class EndpointResolver:
    """Looks up `endpoint` names in the endpoints file (read once, on first use)."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self._data: dict[str, Any] | None = None

    def resolve(self, entry: DeviceEntry, where: str) -> dict[str, Any]:
        """The entry's transport fields, with those of its endpoint filled in."""
        fields = entry.model_dump(exclude_none=True)
        name = fields.pop("endpoint", None)
        if name is None:
            return fields
        if self.path is None:
            raise ConfigError(
                [f"{where}.endpoint: {name!r} given but devices.endpoints_file is not set"]
            )
        if self._data is None:
            try:
                self._data = json.loads(self.path.read_text())
            except FileNotFoundError:
                raise ConfigError(
                    [f"{self.path}: endpoints file not found (is station-sim running?)"]
                ) from None
            except json.JSONDecodeError as exc:
                raise ConfigError([f"{self.path}: not JSON: {exc}"]) from None
        node: Any = self._data
        for part in name.split("."):
            if not isinstance(node, dict) or part not in node:
                raise ConfigError([f"{where}.endpoint: {name!r} is not in {self.path}"])
            node = node[part]
        return {**node, **fields}


def _require(fields: dict[str, Any], keys: tuple[str, ...], where: str) -> None:
    missing = [k for k in keys if k not in fields]
    if missing:
        raise ConfigError([f"{where}: missing {', '.join(missing)} (and no endpoint)"])


def build_drivers(config: StationConfig, base_dir: Path) -> StationDrivers:
    """Driver objects for every device (not yet connected)."""
    if config.devices is None:
        raise ConfigError(["devices: the station config has no [devices] section"])
    dev = config.devices
    resolver = EndpointResolver(base_dir / dev.endpoints_file if dev.endpoints_file else None)

    def serial(entry: DeviceEntry, where: str) -> SerialPortConfig:
        f = resolver.resolve(entry, where)
        _require(f, ("url",), where)
        return SerialPortConfig(url=f["url"], link=LinkConfig(timeout_s=entry.timeout_s))

    def modbus(entry: DeviceEntry, where: str) -> ModbusTcpConfig:
        f = resolver.resolve(entry, where)
        _require(f, ("host", "port"), where)
        return ModbusTcpConfig(
            host=f["host"], port=int(f["port"]), link=LinkConfig(timeout_s=entry.timeout_s)
        )

    drivers = StationDrivers(
        tracker=SerialTracker(SerialTrackerConfig(port=serial(dev.tracker, "devices.tracker"))),
        arm=SerialArm(SerialArmConfig(port=serial(dev.arm, "devices.arm"))),
        plc=ModbusLinePlc(PlcConfig(modbus=modbus(dev.plc, "devices.plc"))),
    )
    for i, robot in enumerate(config.robots):
        where = f"robots[{i}].devices"
        if robot.devices is None:
            raise ConfigError([f"{where}: robot {robot.name} has no devices"])
        rd = robot.devices
        j = resolver.resolve(rd.joints, f"{where}.joints")
        _require(j, ("interface", "channel"), f"{where}.joints")
        options = {k: j[k] for k in ("host", "port") if k in j}
        joints = CanJointReader(
            CanJointConfig(
                interface=j["interface"],
                channel=j["channel"],
                counts_per_deg=rd.counts_per_deg,
                name=f"joints_{robot.name}",
                bus_options=options,
            )
        )
        c = resolver.resolve(rd.camera, f"{where}.camera")
        camera: Camera
        if "source" in c:
            src = str(c["source"])
            camera = OpenCVCamera(OpenCVCameraConfig(source=int(src) if src.isdigit() else src))
        else:
            _require(c, ("host", "port"), f"{where}.camera")
            camera = NetworkCamera(
                NetworkCameraConfig(
                    host=c["host"],
                    port=int(c["port"]),
                    name=f"camera_{robot.name}",
                    link=LinkConfig(timeout_s=max(rd.camera.timeout_s, 2.0)),
                )
            )
        drivers.robots[robot.name] = RobotDrivers(
            motion=ModbusRobotMotion(
                RobotMotionConfig(
                    modbus=modbus(rd.motion, f"{where}.motion"), name=f"motion_{robot.name}"
                )
            ),
            joints=joints,
            camera=camera,
        )
    return drivers
