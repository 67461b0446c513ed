"""What a calibration knows of its cell (`CellData`) and the tracker steps every method shares:
the body frame from the fixture fiducials (H_w_t) and the target frame from its nests (H_t_g)."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from station.calibration.artefact_config import ArtefactConfig
from station.calibration.instruments import Instruments, tracker_point, tracker_shot
from station.calibration.procedure import Procedure
from station.calibration.tracker_frames import RegisteredFrame, body_frame, target_frame
from station.config.calibration_postures import CalibrationPostures
from station.kinematics import RobotModel
from station.sensorcal.board import CharucoSection
from station.vision.sensor import SensorModel

MOVE_TIMEOUT_S = 120.0
# Tracker shots averaged per seated SMR (fiducials, target nests): the tracker's random error
# (air turbulence, ADM/angle noise) drops by √n; its systematics and the SMR's seating do not.
NEST_SHOTS = 4


@dataclass(frozen=True)
class CellData:
    """What the station knows of its cell: certificates, sensor models, measuring postures;
    for the kinematic methods also the robot models and the calibration postures; for the
    sensor method the certified calibration board."""

    artefacts: ArtefactConfig
    sensors: dict[str, SensorModel]
    postures: dict[str, list[int]]
    models: dict[str, RobotModel] = field(default_factory=dict)
    calibration_postures: CalibrationPostures | None = None
    board: CharucoSection | None = None
    # the drift check's posture per robot: a posture calibration (method 1) poses it too
    drift_postures: dict[str, int] = field(default_factory=dict)

    def posed_postures(self, robot: str) -> list[int]:
        """The postures a posture calibration gives a pose: the measuring ones, then the
        drift check's."""
        extra = [self.drift_postures[robot]] if robot in self.drift_postures else []
        return self.postures[robot] + extra


async def _shoot_nests(
    proc: Procedure,
    ins: Instruments,
    names: Iterable[str],
    step: str,
    prompt: Callable[[str], str],
    location: str,
) -> dict[str, np.ndarray]:
    """The mean of NEST_SHOTS tracker shots per nest (T, mm): the SMR asked for by
    `prompt(name)` at the operator location [`location`, index], step `{step}.{name}`."""
    measured = {}
    for i, name in enumerate(names):
        first = await tracker_point(proc, ins, f"{step}.{name}", prompt(name), [location, str(i)])
        repeats = [await tracker_shot(proc, ins, f"{step}.{name}") for _ in range(NEST_SHOTS - 1)]
        measured[name] = np.mean([first, *repeats], axis=0)
    return measured


async def measure_body_frame(proc: Procedure, ins: Instruments, cell: CellData) -> RegisteredFrame:
    """H_w_t from the fixture's fiducials (all re-measured when one is over its limit)."""
    fiducials = cell.artefacts.fixture.fiducials()

    async def attempt() -> RegisteredFrame:
        measured = await _shoot_nests(
            proc,
            ins,
            fiducials,
            "fiducials",
            lambda name: f"Place the SMR in fixture fiducial nest {name}",
            "fiducial",
        )
        return body_frame(fiducials, measured, cell.artefacts.limits.fiducial_residual_mm)

    frame = await proc.retry("fiducials", attempt)
    proc.log(
        "result", "fiducials", H_w_t=frame.H, residuals_mm=frame.residuals_mm, rms_mm=frame.rms_mm
    )
    return frame


async def target_nests_by_tracker(
    proc: Procedure, ins: Instruments, cell: CellData, robot: str, posture: int
) -> RegisteredFrame:
    """H_t_g with the target carried to `posture` by `robot`."""
    nests = cell.artefacts.target.nests()
    step = f"{robot}.posture{posture}"

    async def attempt() -> RegisteredFrame:
        measured = await _shoot_nests(
            proc,
            ins,
            nests,
            step,
            lambda name: f"Place the SMR in target nest {name} ({robot} at posture {posture})",
            "target_nest",
        )
        return target_frame(nests, measured, cell.artefacts.limits.nest_residual_mm)

    return await proc.retry(step, attempt)
