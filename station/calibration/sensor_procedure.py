"""The guided sensor calibration (method "sensor"): each robot's camera and laser planes.

Per robot: the operator mounts the sensor on the rod and sets the calibration board on the
bench beside the robot (its drawing is where the views were taught; every robot's first, then
the robots capture at the same time); the robot carries the sensor through the taught views
(`sensor_views` of config/calibration_postures.toml, one per view of
station/sensorcal/planning.py's `plan_views`); at each view two frames: the board with the ring
light only and the stripes with the laser only. `calibrate_sensor` fits intrinsics, distortion
and both laser planes; the views it refuses (board not found, reprojection outlier) are captured
again and the fit redone, at most `Procedure.max_attempts` times; an error no new capture
changes (too few views, a degenerate set of poses) fails the step at once. The record holds one
`SensorCalibrationRecord` per robot; nothing is stored when a robot fails.
"""

from __future__ import annotations

import asyncio
from typing import Any

from drivers.camera.interface import Lights
from drivers.errors import DeviceError
from station.calibration.cell import MOVE_TIMEOUT_S, CellData
from station.calibration.errors import CalibrationError
from station.calibration.instruments import Instruments
from station.calibration.procedure import Procedure, StepFailed
from station.sensorcal.calibrate import CalibrationSettings, CapturedView, calibrate_sensor
from station.sensorcal.errors import SensorCalibrationError

RING = Lights(laser=False, ring=True)
LASER = Lights(laser=True, ring=False)
RING_EXPOSURE_US = 600.0  # white board squares about 180 DN (bench/bench_sensor_calibration.py)
LASER_EXPOSURE_US = 300.0  # stripe peak on white about 140 DN, no clipping
# A board frame takes a real camera well under a second; the simulated renderer (the board's
# supersampled edges) takes several on a loaded machine, per robot capturing at the same time
# (one simulator process renders them all): the timeout is this times the robots capturing.
CAPTURE_TIMEOUT_S = 60.0


def mount_action(robot: str) -> dict[str, Any]:
    """The prompt action of the method's first step: the sensor on `robot`'s rod and the board
    on the bench beside it (picture `mount-<robot>-sensor-board_on_bench`)."""
    return {"do": "mount", "robot": robot, "tool": "sensor", "with": "board_on_bench"}


async def _capture(
    ins: Instruments, robot: str, step: str, lights: Lights, exposure_us: float, timeout_s: float
) -> Any:
    try:
        frame = await ins.cameras[robot].capture(timeout_s, exposure_us=exposure_us, lights=lights)
    except DeviceError as exc:
        raise CalibrationError(f"{step}: camera of {robot}: {exc}") from None
    ins.counts["images"] += 1
    return frame


async def capture_view(
    proc: Procedure,
    ins: Instruments,
    robot: str,
    name: str,
    posture: int,
    timeout_s: float = CAPTURE_TIMEOUT_S,
) -> CapturedView:
    """Move `robot` to the view's posture; the ring-light and the laser frame there (each
    awaited up to `timeout_s`)."""
    step = f"{robot}.sensor.{name}"
    try:
        await ins.motion[robot].move_to(posture, MOVE_TIMEOUT_S)
    except DeviceError as exc:
        raise CalibrationError(f"{step}: move to posture {posture}: {exc}") from None
    ins.counts["moves"] += 1
    ring = await _capture(ins, robot, step, RING, RING_EXPOSURE_US, timeout_s)
    laser = await _capture(ins, robot, step, LASER, LASER_EXPOSURE_US, timeout_s)
    proc.log("sensor", step, posture=posture, sequences=[ring.sequence, laser.sequence])
    return CapturedView(name=name, ring_image=ring.image, laser_image=laser.image)


def _views_of(cell: CellData, robot: str) -> dict[str, int]:
    """The taught views (name → posture); CalibrationError/StepFailed before anything moves."""
    postures = cell.calibration_postures
    if postures is None or postures.sensor_views is None:
        raise CalibrationError(
            "calibration_postures.sensor_views: not configured (the taught sensor views)"
        )
    if cell.board is None:
        raise CalibrationError("boards_file: no calibration board configured (station.toml)")
    taught, need = postures.sensor_views.count, CalibrationSettings().min_views
    if taught < need:  # refused before the robot moves: no capture changes it
        raise StepFailed(
            f"{robot}.sensor: too few views: {taught} taught (sensor_views), need ≥ {need}"
        )
    return {f"v{k:02d}": n for k, n in enumerate(postures.sensor_views.numbers())}


async def _capture_views(
    proc: Procedure, ins: Instruments, robot: str, by_name: dict[str, int], timeout_s: float
) -> dict[str, CapturedView]:
    async with ins.away(robot):  # neighbours in a shared zone take turns
        return {
            name: await capture_view(proc, ins, robot, name, n, timeout_s)
            for name, n in by_name.items()
        }


async def _fit(
    proc: Procedure,
    ins: Instruments,
    cell: CellData,
    robot: str,
    by_name: dict[str, int],
    views: dict[str, CapturedView],
) -> dict[str, Any]:
    """Fit `robot`'s sensor from its views (refused views captured again, the fit redone):
    its `SensorCalibrationRecord` (as a dict) and the views' postures."""
    board = cell.board
    assert board is not None  # checked by _views_of

    async def attempt() -> Any:
        try:  # seconds of CPU: in a thread, so that the daemon's loop keeps answering
            return await asyncio.to_thread(
                calibrate_sensor, list(views.values()), cell.sensors[robot], board
            )
        except SensorCalibrationError as exc:
            redo = [name for name in exc.views if name in by_name]
            if not redo:  # nothing a new capture changes (too few views, degenerate poses)
                raise StepFailed(f"{robot}.sensor: {exc}") from None
            async with ins.away(robot):  # captured again for the next attempt
                for name in redo:
                    views[name] = await capture_view(proc, ins, robot, name, by_name[name])
            raise CalibrationError(f"{robot}.sensor: {exc}") from None

    record = await proc.retry(f"{robot}.sensor", attempt)
    proc.log(
        "result",
        f"{robot}.sensor",
        reprojection_rms_px=record.reprojection_rms_px,
        method=record.method,
        views=list(record.views),
    )
    return {"sensor": record.model_dump(mode="json"), "postures": by_name}


async def calibrate_sensors(
    proc: Procedure, ins: Instruments, cell: CellData, robots: list[str]
) -> dict[str, Any]:
    """Method sensor for `robots`: the complete record. The operator mounts every robot's
    sensor and sets its board first (one prompt each); then the robots capture their views at
    the same time (each its own camera, bench and board); then each robot's fit, with its
    redos, one after the other (one prompt and retry at a time)."""
    views_of = {r: _views_of(cell, r) for r in robots}
    for robot in robots:
        await proc.ask(
            f"{robot}.sensor.mount",
            f"Mount the sensor on {robot} and set the calibration board on the bench beside it",
            mount_action(robot),
        )
    try:
        async with asyncio.TaskGroup() as tg:  # a failed robot cancels the others' captures
            timeout_s = CAPTURE_TIMEOUT_S * len(robots)
            tasks = {
                r: tg.create_task(_capture_views(proc, ins, r, views_of[r], timeout_s))
                for r in robots
            }
    except ExceptionGroup as group:  # the first robot's error, as one robot's would be
        raise group.exceptions[0] from None
    per_robot = {r: await _fit(proc, ins, cell, r, views_of[r], tasks[r].result()) for r in robots}
    return {
        "method": "sensor",
        "robots": per_robot,
        "events": proc.events,
        "workload": dict(ins.counts),
    }
