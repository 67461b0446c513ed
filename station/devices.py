"""The station's drivers, built from its config through one driver registry.

Every device entry names its driver (`driver = "netcam"`); `DRIVERS` maps that name to the
role it fills, the transport fields it needs and the factory that builds it, as python-can's
interface registry does. An entry that names an `endpoint` takes its transport fields from the
endpoints file the simulated cell writes; an entry with transport fields is a real device.
Nothing here knows the simulator.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers.arm.interface import MeasuringArm
from drivers.arm.serial_arm import SerialArm, SerialArmConfig
from drivers.base import LinkConfig
from drivers.camera.interface import Camera
from drivers.camera.network_camera import NetworkCamera, NetworkCameraConfig
from drivers.camera.opencv_camera import OpenCVCamera, OpenCVCameraConfig
from drivers.can_joints.interface import JointReadout
from drivers.can_joints.reader import CanJointConfig, CanJointReader
from drivers.device import Device
from drivers.modbus_tcp import ModbusTcpConfig
from drivers.plc.client import ModbusLinePlc, PlcConfig
from drivers.plc.interface import LinePlc
from drivers.robot_motion.client import ModbusRobotMotion, RobotMotionConfig
from drivers.robot_motion.interface import RobotMotion
from drivers.serial_line.device import SerialPortConfig
from drivers.tracker.interface import LaserTracker
from drivers.tracker.serial_tracker import SerialTracker, SerialTrackerConfig
from station.approach import ApproachMotion
from station.config import ConfigError, DeviceEntry, StationConfig

ROLES = ("tracker", "arm", "plc", "motion", "joints", "camera")
"""The device slots of a station: `devices.<role>` (shared) and `robots[i].devices.<role>`."""


@dataclass(frozen=True)
class DeviceSpec:
    """What a factory gets: the entry's transport fields (endpoint resolved), the device name
    (as in health reports, e.g. "camera_r1"), the entry's request timeout (s) and, for joint
    readouts, the encoder counts per degree of axes 1..6."""

    fields: dict[str, Any]
    name: str
    timeout_s: float
    counts_per_deg: tuple[float, ...] = ()


@dataclass(frozen=True)
class Driver:
    """One registry entry: the role it fills, the transport fields it needs, its factory."""

    role: str
    needs: tuple[str, ...]
    build: Callable[[DeviceSpec], Device]


def _serial(spec: DeviceSpec) -> SerialPortConfig:
    return SerialPortConfig(url=spec.fields["url"], link=LinkConfig(timeout_s=spec.timeout_s))


def _modbus(spec: DeviceSpec) -> ModbusTcpConfig:
    f = spec.fields
    return ModbusTcpConfig(
        host=f["host"], port=int(f["port"]), link=LinkConfig(timeout_s=spec.timeout_s)
    )


def _joints(spec: DeviceSpec, interface: str, options: dict[str, Any]) -> CanJointReader:
    return CanJointReader(
        CanJointConfig(
            interface=interface,
            channel=spec.fields["channel"],
            counts_per_deg=spec.counts_per_deg,
            name=spec.name,
            bus_options=options,
        )
    )


def _socketcand_joints(spec: DeviceSpec) -> CanJointReader:
    f = spec.fields
    if f.get("interface", "socketcand") != "socketcand":
        raise ConfigError(
            [f"{spec.name}: driver socketcand_joints, but its endpoint is a {f['interface']} bus"]
        )
    return _joints(spec, "socketcand", {"host": f["host"], "port": int(f["port"])})


def _can_joints(spec: DeviceSpec) -> CanJointReader:
    f = spec.fields
    return _joints(spec, f["interface"], {k: f[k] for k in ("host", "port") if k in f})


def _opencv_camera(spec: DeviceSpec) -> OpenCVCamera:
    src = str(spec.fields["source"])
    return OpenCVCamera(
        OpenCVCameraConfig(source=int(src) if src.isdigit() else src, name=spec.name)
    )


def _netcam(spec: DeviceSpec) -> NetworkCamera:
    f = spec.fields
    return NetworkCamera(
        NetworkCameraConfig(
            host=f["host"],
            port=int(f["port"]),
            name=spec.name,
            link=LinkConfig(timeout_s=max(spec.timeout_s, 2.0)),
        )
    )


DRIVERS: dict[str, Driver] = {
    "serial_tracker": Driver(
        "tracker",
        ("url",),
        lambda s: SerialTracker(SerialTrackerConfig(port=_serial(s), name=s.name)),
    ),
    "serial_arm": Driver(
        "arm", ("url",), lambda s: SerialArm(SerialArmConfig(port=_serial(s), name=s.name))
    ),
    "modbus_plc": Driver(
        "plc",
        ("host", "port"),
        lambda s: ModbusLinePlc(PlcConfig(modbus=_modbus(s), name=s.name)),
    ),
    "modbus_robot": Driver(
        "motion",
        ("host", "port"),
        lambda s: ModbusRobotMotion(RobotMotionConfig(modbus=_modbus(s), name=s.name)),
    ),
    "socketcand_joints": Driver("joints", ("channel", "host", "port"), _socketcand_joints),
    "can_joints": Driver("joints", ("interface", "channel"), _can_joints),
    "opencv_camera": Driver("camera", ("source",), _opencv_camera),
    "netcam": Driver("camera", ("host", "port"), _netcam),
}
"""Driver name (the `driver` of a device entry) -> registry entry."""


def entry_errors(entry: DeviceEntry, role: str, where: str) -> list[str]:
    """What is wrong with one device entry at `where` (e.g. "robots[2].devices.camera") for
    `role`, without reading any endpoints file: unknown driver, a driver of another role, or
    transport fields missing where no endpoint gives them."""
    driver = DRIVERS.get(entry.driver)
    if driver is None:
        return [
            f"{where}.driver: unknown driver {entry.driver!r} "
            f"(known drivers: {', '.join(sorted(DRIVERS))})"
        ]
    if driver.role != role:
        fitting = sorted(n for n, d in DRIVERS.items() if d.role == role)
        return [
            f"{where}.driver: {entry.driver!r} is a {driver.role} driver; a {role} takes one "
            f"of: {', '.join(fitting)}"
        ]
    if entry.endpoint is None:
        missing = [k for k in driver.needs if getattr(entry, k) is None]
        if missing:
            return [
                f"{where}: driver {entry.driver} needs {' and '.join(missing)} (or an endpoint)"
            ]
    return []


def device_entries(config: StationConfig) -> list[tuple[str, str, DeviceEntry]]:
    """Every device entry the config has, as (where, role, entry)."""
    out = []
    if config.devices is not None:
        for role in ("tracker", "arm", "plc"):
            out.append((f"devices.{role}", role, getattr(config.devices, role)))
    for i, robot in enumerate(config.robots):
        if robot.devices is not None:
            for role in ("motion", "joints", "camera"):
                out.append((f"robots[{i}].devices.{role}", role, getattr(robot.devices, role)))
    return out


def check_devices(config: StationConfig) -> None:
    """Every device entry names a known driver of its role with what it needs (ConfigError
    listing all problems); what `stationctl check-config` and `build_drivers` check. A config
    without device sections passes (it cannot run a daemon, but its other files can be used)."""
    errors = [
        e for where, role, entry in device_entries(config) for e in entry_errors(entry, role, where)
    ]
    if errors:
        raise ConfigError(errors)


@dataclass
class RobotDrivers:
    """One robot's drivers, by role."""

    motion: RobotMotion
    joints: JointReadout
    camera: Camera


@dataclass
class StationDrivers:
    """Every driver of the station, by role."""

    tracker: LaserTracker
    arm: MeasuringArm
    plc: LinePlc
    robots: dict[str, RobotDrivers] = field(default_factory=dict)

    def all(self, robots: list[str] | None = None) -> list[Device]:
        """The shared devices and those of `robots` (default: every robot)."""
        out: list[Device] = [self.tracker, self.arm, self.plc]
        for name, r in self.robots.items():
            if robots is None or name in robots:
                out += [r.motion, r.joints, r.camera]
        return out


class EndpointResolver:
    """Looks up `endpoint` names in the endpoints file (read once, on first use), or in the
    endpoints given directly."""

    def __init__(self, path: Path | None, data: dict[str, Any] | None = None) -> None:
        self.path = path
        self._data = data

    def resolve(self, entry: DeviceEntry, where: str) -> dict[str, Any]:
        """The entry's transport fields, with those of its endpoint filled in."""
        fields = entry.model_dump(exclude_none=True, exclude={"driver", "timeout_s"})
        name = fields.pop("endpoint", None)
        if name is None:
            return fields
        if self._data is None:
            if self.path is None:
                raise ConfigError(
                    [f"{where}.endpoint: {name!r} given but devices.endpoints_file is not set"]
                )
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


def build_drivers(
    config: StationConfig, base_dir: Path, endpoints: dict[str, Any] | None = None
) -> StationDrivers:
    """Driver objects for every device (not yet connected). `endpoints`: the sim cell's
    endpoints, instead of reading `devices.endpoints_file` (relative to `base_dir`)."""
    if config.devices is None:
        raise ConfigError(["devices: the station config has no [devices] section"])
    missing = [f"robots[{i}].devices" for i, r in enumerate(config.robots) if r.devices is None]
    if missing:
        raise ConfigError([f"{where}: the robot has no devices" for where in missing])
    check_devices(config)
    ep_file = config.devices.endpoints_file
    resolver = EndpointResolver(base_dir / ep_file if ep_file else None, endpoints)

    def build(where: str, entry: DeviceEntry, name: str, counts: tuple[float, ...] = ()) -> Any:
        driver = DRIVERS[entry.driver]
        fields = resolver.resolve(entry, where)
        missing = [k for k in driver.needs if k not in fields]
        if missing:
            raise ConfigError(
                [
                    f"{where}: driver {entry.driver} needs {' and '.join(missing)}, "
                    f"its endpoint {entry.endpoint!r} has none"
                ]
            )
        try:
            return driver.build(DeviceSpec(fields, name, entry.timeout_s, counts))
        except ConfigError:
            raise
        except ValueError as exc:  # a driver config's own check (port range, interface, ...)
            raise ConfigError([f"{where}: {exc}"]) from None

    dev = config.devices
    drivers = StationDrivers(
        tracker=build("devices.tracker", dev.tracker, "tracker"),
        arm=build("devices.arm", dev.arm, "arm"),
        plc=build("devices.plc", dev.plc, "line_plc"),
    )
    for i, robot in enumerate(config.robots):
        where, rd, r = f"robots[{i}].devices", robot.devices, robot.name
        assert rd is not None  # checked above
        motion: RobotMotion = build(f"{where}.motion", rd.motion, f"motion_{r}")
        drivers.robots[r] = RobotDrivers(
            motion=ApproachMotion(motion) if config.motion.approach_postures else motion,
            joints=build(f"{where}.joints", rd.joints, f"joints_{r}", rd.counts_per_deg),
            camera=build(f"{where}.camera", rd.camera, f"camera_{r}"),
        )
    return drivers
