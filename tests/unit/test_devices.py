"""The driver registry: every device entry names its driver; endpoints fill in the transport."""

from __future__ import annotations

from pathlib import Path

import pytest

from drivers.camera.network_camera import NetworkCamera
from drivers.camera.opencv_camera import OpenCVCamera
from drivers.can_joints.interface import JointReadout
from drivers.can_joints.reader import CanJointReader
from drivers.device import Device
from drivers.plc.client import ModbusLinePlc
from drivers.robot_motion.client import ModbusRobotMotion
from station.approach import ApproachMotion
from station.config import ConfigError, StationConfig, load_station_config
from station.devices import DRIVERS, ROLES, build_drivers, check_devices
from tests.hil.conftest import NOWHERE

CONFIG = Path(__file__).resolve().parents[2] / "config"


def shipped() -> StationConfig:
    return load_station_config(CONFIG / "station.toml")


def with_entry(config: StationConfig, robot: int, role: str, **fields: object) -> StationConfig:
    """The config with one robot device entry replaced."""
    data = config.model_dump()
    data["robots"][robot]["devices"][role] = {"timeout_s": 2.0, **fields}
    return StationConfig.model_validate(data)


def test_every_driver_fills_a_known_role():
    assert {d.role for d in DRIVERS.values()} == set(ROLES)


def test_the_shipped_station_builds_from_endpoints_with_device_names():
    drivers = build_drivers(shipped(), CONFIG, NOWHERE)
    assert isinstance(drivers.plc, ModbusLinePlc)
    r2 = drivers.robots["r2"]
    assert isinstance(r2.motion, ApproachMotion)  # config [motion] approach_postures = true
    assert isinstance(r2.motion.motion, ModbusRobotMotion)
    assert isinstance(r2.joints, CanJointReader)
    assert isinstance(r2.joints, JointReadout)
    assert r2.joints.config.interface == "socketcand"
    assert r2.joints.config.channel == "can1"
    assert isinstance(r2.camera, NetworkCamera)
    names = [d.name for d in drivers.all()]
    assert names[:3] == ["tracker", "arm", "line_plc"]
    assert "camera_r4" in names
    assert len(names) == 3 + 3 * 4
    assert all(isinstance(d, Device) and not d.reconnecting for d in drivers.all())
    assert [d.name for d in drivers.all(["r1"])][3:] == ["motion_r1", "joints_r1", "camera_r1"]


def test_real_transports_need_no_endpoint():
    config = with_entry(shipped(), 0, "camera", driver="opencv_camera", source="0")
    config = with_entry(config, 0, "joints", driver="can_joints", interface="virtual", channel="x")
    drivers = build_drivers(config, CONFIG, NOWHERE)
    camera = drivers.robots["r1"].camera
    assert isinstance(camera, OpenCVCamera)
    assert camera.name == "camera_r1"
    assert drivers.robots["r1"].joints.config.interface == "virtual"


def test_unknown_driver_names_the_entry_and_the_known_drivers():
    config = with_entry(shipped(), 2, "camera", driver="gige", endpoint="robots.r3.camera")
    with pytest.raises(ConfigError) as exc:
        check_devices(config)
    assert exc.value.errors == [
        "robots[2].devices.camera.driver: unknown driver 'gige' (known drivers: "
        + ", ".join(sorted(DRIVERS))
        + ")"
    ]


def test_a_bus_other_than_the_drivers_is_refused():
    endpoints = {**NOWHERE, "robots": {**NOWHERE["robots"]}}
    endpoints["robots"]["r1"] = {**endpoints["robots"]["r1"], "joints": {"interface": "pcan"}}
    endpoints["robots"]["r1"]["joints"] |= {"channel": "PCAN_USBBUS1", "host": "h", "port": 1}
    with pytest.raises(ConfigError, match=r"joints_r1: driver socketcand_joints, but its endpoint"):
        build_drivers(shipped(), CONFIG, endpoints)


def test_an_endpoint_without_the_drivers_fields_names_the_entry():
    endpoints = {**NOWHERE, "plc": {"host": "127.0.0.1"}}
    with pytest.raises(ConfigError, match=r"devices.plc: driver modbus_plc needs port"):
        build_drivers(shipped(), CONFIG, endpoints)
