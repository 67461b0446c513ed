"""The instruments a calibration procedure uses, behind the driver interfaces.

A tracker shot and an arm probe run ride out a short outage of their instrument as a cycle
step does (`station.outage`): a lost link that comes back within
`Instruments.outage_window_s` (`[cycle] outage_ride_through_s`) costs a delay and the step is
run again; only a link not back within the window fails the attempt (a redo of the step).
Robot moves run inside `Instruments.away(robot)`: the interference zones of station.calibration
.zones.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
from collections.abc import Awaitable, Callable
from contextlib import AbstractAsyncContextManager
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np

from drivers.arm.interface import MeasuringArm, ProbePoint
from drivers.camera.interface import Camera
from drivers.can_joints.interface import JointReadout
from drivers.device import Device
from drivers.errors import DeviceError
from drivers.robot_motion.interface import RobotMotion
from drivers.tracker.interface import LaserTracker
from station.calibration.artefacts import KeyFrame, ProbedSphere, key_frame, probed_sphere
from station.calibration.errors import CalibrationError
from station.calibration.procedure import Procedure
from station.calibration.zones import CalibrationZones
from station.outage import Outage, through_outage
from station.vision.sensor import SensorModel

ARM_POINT_TIMEOUT_S = 600.0
KEY_POINTS = {"face": 30, "pin": 20, "keyway_left": 24, "keyway_right": 24}
SPHERE_POINTS = 12
T = TypeVar("T")
log = logging.getLogger(__name__)


@dataclass
class Instruments:
    """Drivers by role; cameras, motion and joint readouts by robot name. outage_window_s:
    how long a tracker or arm step waits for its instrument's lost link to come back (s,
    counted from the moment the outage was first met, over the whole run)."""

    tracker: LaserTracker
    arm: MeasuringArm
    cameras: dict[str, Camera]
    motion: dict[str, RobotMotion]
    joints: dict[str, JointReadout] = field(default_factory=dict)
    counts: dict[str, int] = field(
        default_factory=lambda: {"tracker": 0, "arm_points": 0, "images": 0, "moves": 0}
    )
    outage_window_s: float = 0.0
    zones: CalibrationZones | None = None  # none: no zones between the robots
    _outages: dict[str, Outage] = field(default_factory=dict)

    def away(self, robot: str) -> AbstractAsyncContextManager[None]:
        """Around a robot's calibration moves: its shared zones held, then the robot parked
        (`CalibrationZones.away`); nothing without zones."""
        if self.zones is None:
            return contextlib.nullcontext()
        return self.zones.away(robot, self.motion[robot])

    async def through_outage(
        self, device: Device, what: str, step: Callable[[], Awaitable[T]]
    ) -> T:
        """`step` run again after a lost link of `device` that came back within the window
        (`station.outage.through_outage`); Disconnected when it did not."""
        outage = self._outages.setdefault(device.name, Outage([device], self.outage_window_s))
        waited_s = outage.waited_s
        try:
            return await through_outage(outage, what, step)
        finally:
            if outage.waited_s > waited_s:
                log.warning(
                    "%s: waited %.2f s for %s to reconnect", what, outage.waited_s - waited_s,
                    device.name,
                )  # fmt: skip


async def tracker_point(
    proc: Procedure, ins: Instruments, step: str, text: str, location: list[str]
) -> np.ndarray:
    """Ask for the SMR at `location`, then measure it (T, mm); instrument errors are a redo."""
    await proc.ask(step, text, {"do": "place_smr", "location": location}, "tracker")
    return await tracker_shot(proc, ins, step)


async def tracker_shot(proc: Procedure, ins: Instruments, step: str) -> np.ndarray:
    """Measure the SMR where it is (T, mm), no prompt; an instrument error is CalibrationError."""
    try:
        m = await ins.through_outage(ins.tracker, f"{step}: tracker", ins.tracker.measure)
    except DeviceError as exc:
        raise CalibrationError(f"{step}: tracker: {exc}") from None
    ins.counts["tracker"] += 1
    proc.log("tracker", step, xyz_mm=m.xyz_mm, std_mm=m.std_mm, sequence=m.sequence)
    return m.xyz_mm


async def probe_spheres(
    proc: Procedure,
    ins: Instruments,
    step: str,
    artefacts: dict[str, tuple[str, list[str]]],
    sphere_radius_mm: float,
    rms_limit_mm: float,
) -> dict[str, np.ndarray]:
    """Probe named spheres one after the other: name -> (what to call it, artefact); centres (A)."""
    centres = {}
    for name, (what, artefact) in artefacts.items():
        sphere = await arm_sphere(
            proc, ins, f"{step}.{name}", what, artefact, sphere_radius_mm, rms_limit_mm
        )
        centres[name] = sphere.centre_mm
    return centres


async def arm_points(
    proc: Procedure, ins: Instruments, step: str, text: str, artefact: list[str], n: int
) -> tuple[np.ndarray, float]:
    """Prompt a probe run of n points on an artefact; returns probe centres (A) and radius.
    A run cut by a lost arm link that came back within the window is prompted again."""

    async def run() -> list[ProbePoint]:
        ins.arm.clear_points()
        await proc.show(step, text, {"do": "probe", "artefact": artefact, "points": n}, "arm", n)
        return await ins.arm.read_points(n, ARM_POINT_TIMEOUT_S)

    try:
        points = await ins.through_outage(ins.arm, f"{step}: arm", run)
    except DeviceError as exc:
        raise CalibrationError(f"{step}: arm: {exc}") from None
    ins.counts["arm_points"] += len(points)
    P = np.array([p.xyz_mm for p in points])
    radius = points[0].radius_mm
    proc.log("arm", step, points_mm=P, probe_radius_mm=radius)
    return P, radius


async def arm_sphere(
    proc: Procedure,
    ins: Instruments,
    step: str,
    what: str,
    artefact: list[str],
    sphere_radius_mm: float,
    rms_limit_mm: float,
) -> ProbedSphere:
    """Probe a sphere and fit its centre (A), radius compensated; a bad fit is a redo."""

    async def attempt() -> ProbedSphere:
        P, r = await arm_points(
            proc,
            ins,
            step,
            f"Probe {what} with {SPHERE_POINTS} points spread over its upper half",
            artefact,
            SPHERE_POINTS,
        )
        return probed_sphere(P, r, sphere_radius_mm, name=step, rms_limit_mm=rms_limit_mm)

    sphere = await proc.retry(step, attempt)
    proc.log("result", step, centre_mm=sphere.centre_mm, rms_mm=sphere.rms_mm)
    return sphere


async def arm_key(
    proc: Procedure,
    ins: Instruments,
    step: str,
    owner: str,
    robot: str,
    max_x_uncertainty_deg: float,
) -> KeyFrame:
    """Probe a key interface (face, pin hole, both keyway walls) and build its frame (A)."""
    texts = {
        "face": "the mating face, spread around the pin hole",
        "pin": "the pin hole wall, at several depths",
        "keyway_left": "the keyway's left wall (looking from the pin hole), along its length",
        "keyway_right": "the keyway's right wall, along its length",
    }

    async def attempt() -> KeyFrame:
        runs = {}
        for surface, n in KEY_POINTS.items():
            runs[surface], r = await arm_points(
                proc,
                ins,
                f"{step}.{surface}",
                f"Probe the {owner} key of {robot}: {texts[surface]} ({n} points)",
                ["key", owner, surface],
                n,
            )
        return key_frame(
            runs["face"],
            runs["pin"],
            runs["keyway_left"],
            runs["keyway_right"],
            r,
            name=step,
            max_x_uncertainty_deg=max_x_uncertainty_deg,
        )

    frame = await proc.retry(step, attempt)
    proc.log(
        "result",
        step,
        H_a_k=frame.H_a_k,
        x_uncertainty_deg=frame.x_uncertainty_deg,
        face_rms_mm=frame.face_rms_mm,
        pin_rms_mm=frame.pin_rms_mm,
    )
    return frame


async def sensor_spheres(
    proc: Procedure,
    ins: Instruments,
    step: str,
    robot: str,
    sensor: SensorModel,
    known: dict[str, np.ndarray],
    radius_mm: float,
) -> dict[str, np.ndarray]:
    """Sphere centres (S) seen by robot's sensor, named by matching the known layout."""
    try:
        frame = await ins.cameras[robot].capture(
            exposure_us=sensor.exposure.calibration_exposure_us
        )
    except DeviceError as exc:
        raise CalibrationError(f"{step}: camera of {robot}: {exc}") from None
    ins.counts["images"] += 1
    from station.vision.sphere import measure_spheres  # scipy.sparse/spatial: on first use

    results = measure_spheres(frame.image, sensor, radius_mm, len(known))
    failed = [r.quality for r in results if not r.ok]
    if failed:
        q = failed[0]
        raise CalibrationError(f"{step}: sensor of {robot}: {q.reason}: {q.detail}")
    centres = np.array([r.centre_s_mm for r in results])
    named = match_layout(known, centres, step)
    proc.log(
        "sensor",
        step,
        centres_s_mm=named,
        sequence=frame.sequence,
        residuals_mm=[r.quality.residual_rms_mm for r in results],
    )
    return named


def match_layout(
    known: dict[str, np.ndarray], found: np.ndarray, step: str, tolerance_mm: float = 0.5
) -> dict[str, np.ndarray]:
    """Name found points by the permutation whose pairwise distances fit the known layout."""
    names = list(known)
    K = np.array([known[n] for n in names])
    dk = np.linalg.norm(K[:, None] - K[None], axis=2)
    best, best_err = None, np.inf
    for perm in itertools.permutations(range(len(found))):
        F = found[list(perm)]
        err = np.abs(np.linalg.norm(F[:, None] - F[None], axis=2) - dk).max()
        if err < best_err:
            best, best_err = perm, err
    if best is None or best_err > tolerance_mm:
        raise CalibrationError(
            f"{step}: the measured spheres do not match the certified layout (worst distance "
            f"error {best_err:.3f} mm, limit {tolerance_mm} mm)"
        )
    return {n: found[i] for n, i in zip(names, best, strict=True)}
