"""The calibration methods, one object each, registered by name (`METHODS`): the guided
procedure that makes a record, the schema the record must satisfy before it is stored, and the
sensor pose source a measurement cycle builds from a stored record. `run_calibration` and
`pose_source` are what the daemon, the assembly and the benches call.

Method 1 ("posture"): the pose H_w_s stored for each measuring posture. Methods 2 and 2c
("kinematic", "kinematic_compensated"): H_w_b · FK(q) · H_f_s with the joints read at the
posture, from the record's `Method2Calibration` (nominal or identified model). Frames: W body,
S sensor (docs/zenoh-api.md, station/calibration).

Method "sensor" is a local calibration: each robot's camera and laser planes
(`SensorCalibrationRecord`), used by the vision, never a pose source; the store activates it
apart from the global calibration (station/store/calibrations.py).
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from station.api.models import CalibrationMethod
from station.calibration.cell import CellData
from station.calibration.errors import CalibrationError
from station.calibration.instruments import Instruments
from station.calibration.method1_procedure import calibrate_method1
from station.calibration.method2 import Method2Calibration
from station.calibration.method2_procedure import (
    calibrate_kinematic,
    calibrate_kinematic_compensated,
)
from station.calibration.procedure import Procedure
from station.calibration.robot_thermal import record_temperature
from station.calibration.sensor_procedure import calibrate_sensors
from station.config import describe_error, dotted_path
from station.sensorcal.record import SensorCalibrationRecord, to_sensor_model
from station.vision.sensor import SensorModel

PoseSource = Callable[[int, np.ndarray], np.ndarray]
"""(posture number, joints read in rad, controller convention) -> H_w_s (mm)."""

Procedure_ = Callable[[Procedure, Instruments, CellData, list[str]], Awaitable[dict[str, Any]]]

Matrix4 = list[list[float]]


class _Record(BaseModel):
    """The fields of a record the pose source reads; the rest (events, residuals) is kept."""

    model_config = ConfigDict(extra="allow")


class PosturePose(_Record):
    H_w_s: Matrix4 = Field(min_length=4, max_length=4)


class PostureRobot(_Record):
    postures: dict[str, PosturePose]


class PostureRecord(_Record):
    method: Literal["posture"]
    robots: dict[str, PostureRobot]


class KinematicRobot(_Record):
    calibration: dict[str, Any]


class KinematicRecord(_Record):
    method: Literal["kinematic", "kinematic_compensated"]
    robots: dict[str, KinematicRobot]


class SensorRobot(_Record):
    sensor: SensorCalibrationRecord


class SensorRecord(_Record):
    method: Literal["sensor"]
    robots: dict[str, SensorRobot]


def _no_poses(robot: str, _record: SensorRecord) -> PoseSource:
    raise CalibrationError(
        f"{robot}: a sensor calibration gives no sensor pose; a global calibration does"
    )


def sensor_model(robot: str, record: dict[str, Any], nominal: SensorModel) -> SensorModel:
    """Robot `robot`'s sensor as its stored sensor calibration says (CalibrationError if the
    record is not a sensor calibration covering it)."""
    parsed = METHODS[CalibrationMethod.SENSOR].check(record, [robot])
    try:
        return to_sensor_model(parsed.robots[robot].sensor, nominal)
    except ValueError as exc:
        raise CalibrationError(f"{robot}: sensor calibration: {exc}") from None


def _posture_poses(robot: str, record: PostureRecord) -> PoseSource:
    postures = record.robots[robot].postures

    def by_posture(posture: int, _q: np.ndarray) -> np.ndarray:
        try:
            return np.array(postures[str(posture)].H_w_s)
        except KeyError:
            raise CalibrationError(
                f"{robot}: the active calibration (method 1) has no pose for posture "
                f"{posture}; calibrate this posture"
            ) from None

    return by_posture


def _model_poses(robot: str, record: KinematicRecord) -> PoseSource:
    cal = Method2Calibration.from_dict(record.robots[robot].calibration)

    def by_model(_posture: int, q_ctrl_rad: np.ndarray) -> np.ndarray:
        return cal.H_w_s(np.asarray(q_ctrl_rad, dtype=float))

    return by_model


async def _cell_c(ins: Instruments) -> float | None:
    return None if ins.cell_temperature is None else await ins.cell_temperature()


@dataclass(frozen=True)
class Method:
    """One calibration method: procedure, record schema, pose source."""

    name: CalibrationMethod
    procedure: Procedure_
    record_schema: type[PostureRecord] | type[KinematicRecord] | type[SensorRecord]
    poses: Callable[[str, Any], PoseSource]

    async def run(
        self, proc: Procedure, ins: Instruments, cell: CellData, robots: list[str]
    ) -> dict[str, Any]:
        """The guided procedure for `robots`; the complete record with the cell temperature it
        was taken at (`temperature`), checked against the schema (CalibrationError naming the
        field), not yet stored."""
        start_c = await _cell_c(ins)
        record = await self.procedure(proc, ins, cell, robots)
        record["temperature"] = record_temperature(start_c, await _cell_c(ins))
        self.check(record, robots)
        return record

    def check(self, record: dict[str, Any], robots: list[str]) -> Any:
        """The record as its schema (CalibrationError naming the field), covering `robots`."""
        try:
            parsed = self.record_schema.model_validate(record)
        except ValidationError as exc:
            problems = [
                f"record.{dotted_path(e['loc'])}: {describe_error(e)}" for e in exc.errors()
            ]
            raise CalibrationError(f"{self.name}: " + "; ".join(problems)) from None
        if parsed.method != self.name:
            raise CalibrationError(f"record.method: {parsed.method!r} is not {self.name!r}")
        missing = [r for r in robots if r not in parsed.robots]
        if missing:
            raise CalibrationError(f"record.robots: no entry for {missing}")
        return parsed

    def pose_source(self, robot: str, record: dict[str, Any]) -> PoseSource:
        """H_w_s of `robot` from a stored record of this method (CalibrationError if the
        record does not hold what the method needs)."""
        return self.poses(robot, self.check(record, [robot]))


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method(CalibrationMethod.POSTURE, calibrate_method1, PostureRecord, _posture_poses),
        Method(CalibrationMethod.KINEMATIC, calibrate_kinematic, KinematicRecord, _model_poses),
        Method(
            CalibrationMethod.KINEMATIC_COMPENSATED,
            calibrate_kinematic_compensated,
            KinematicRecord,
            _model_poses,
        ),
        Method(CalibrationMethod.SENSOR, calibrate_sensors, SensorRecord, _no_poses),
    )
}


def method(name: str) -> Method:
    """The method registered as `name`; CalibrationError listing the available ones."""
    found = METHODS.get(name)
    if found is None:
        raise CalibrationError(
            f"method: {name!r} is not available in this build (available: {', '.join(METHODS)})"
        )
    return found


def pose_source(robot: str, record: dict[str, Any]) -> PoseSource:
    """The H_w_s function of `robot` from a stored calibration record, by its method."""
    return method(str(record.get("method"))).pose_source(robot, record)


async def run_calibration(
    name: str, proc: Procedure, ins: Instruments, cell: CellData, robots: list[str]
) -> dict[str, Any]:
    """Run the procedure of method `name` for `robots`: the complete, checked record (not yet
    stored); CalibrationError for an unknown method."""
    return await method(name).run(proc, ins, cell, robots)
