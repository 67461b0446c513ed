"""The guided procedure of method 1 (see `method1` for the mathematics).

Order, per docs/architecture.md (method 1): body fiducials with the tracker (H_w_t); then for
each robot, with the arm at that robot's calibration site: the sensor on the bench sees the
sphere plate and the arm probes the same spheres (H_a_s), the arm probes the sensor's key
(H_k_s); the target on the bench: the arm probes its seated SMRs (H_a_g) and its key (H_k_g);
H_g_s by interchangeability; the target goes onto the rod and the robot carries it through every
measuring posture while the tracker measures its nests (H_t_g(j)); the sensor goes back on.
Result: H_w_s(j) per posture.
"""

from __future__ import annotations

import asyncio
from typing import Any

import numpy as np

from drivers.errors import DeviceError
from station.calibration.cell import (
    MOVE_TIMEOUT_S,
    CellData,
    measure_body_frame,
    target_nests_by_tracker,
)
from station.calibration.covariance import method1_covariances
from station.calibration.errors import CalibrationError
from station.calibration.instruments import Instruments, arm_key, probe_spheres, sensor_spheres
from station.calibration.method1 import (
    SensorInArm,
    posture_transform,
    sensor_in_arm,
    sensor_on_target,
    target_in_arm,
)
from station.calibration.procedure import Procedure, jsonable
from station.calibration.tracker_frames import RegisteredFrame

PLATE_IMAGES = 4


async def calibrate_robot(
    proc: Procedure, ins: Instruments, cell: CellData, robot: str, H_w_t: np.ndarray
) -> dict[str, Any]:
    """Method 1 for one robot: H_g_s at the bench, then H_w_s(j) for all its postures."""
    art, lim = cell.artefacts, cell.artefacts.limits
    await proc.ask(
        f"{robot}.arm",
        f"Set the measuring arm up at the calibration site of {robot}",
        {"do": "move_arm", "robot": robot},
        "arm",
    )
    await proc.ask(
        f"{robot}.bench",
        f"Take the sensor off {robot} and lay it on the calibration "
        "bench, the sphere plate in front of it",
        {"do": "sensor_to_bench", "robot": robot},
    )
    plate = {f"S{i + 1}": np.array(c) for i, c in enumerate(art.sphere_plate.centers_p_mm)}

    async def plate_attempt() -> SensorInArm:
        images = [
            await sensor_spheres(
                proc,
                ins,
                f"{robot}.plate.sensor{k + 1}",
                robot,
                cell.sensors[robot],
                plate,
                art.sphere_plate.radius_mm,
            )
            for k in range(PLATE_IMAGES)
        ]
        seen = {n: np.mean([c[n] for c in images], axis=0) for n in plate}
        probed = await probe_spheres(
            proc,
            ins,
            f"{robot}.plate",
            {n: (f"plate sphere {n}", ["plate_sphere", str(i)]) for i, n in enumerate(plate)},
            art.sphere_plate.radius_mm,
            lim.arm_sphere_rms_mm,
        )
        return sensor_in_arm(
            seen, probed, lim.sensor_sphere_registration_rms_mm, lim.min_sphere_triangle_angle_deg
        )

    s_in_a = await proc.retry(f"{robot}.plate", plate_attempt)
    proc.log(
        "result",
        f"{robot}.plate",
        H_a_s=s_in_a.H_a_s,
        residuals_mm=s_in_a.residuals_mm,
        triangle_angle_deg=s_in_a.triangle_angle_deg,
    )
    key_s = await arm_key(
        proc, ins, f"{robot}.key_sensor", "sensor", robot, lim.key_max_x_uncertainty_deg
    )
    await proc.ask(
        f"{robot}.target_bench",
        "Lay the target on the calibration bench",
        {"do": "target_to_bench"},
    )
    nests = art.target.nests()

    async def nests_attempt() -> RegisteredFrame:
        centres = await probe_spheres(
            proc,
            ins,
            f"{robot}.target_arm",
            {
                n: (f"the SMR seated in target nest {n}", ["target_smr", str(j)])
                for j, n in enumerate(nests)
            },
            art.target.smr_radius_mm,
            lim.arm_sphere_rms_mm,
        )
        return target_in_arm(nests, centres, lim.nest_residual_mm)

    g_in_a = await proc.retry(f"{robot}.target_arm", nests_attempt)
    key_g = await arm_key(
        proc, ins, f"{robot}.key_target", "target", robot, lim.key_max_x_uncertainty_deg
    )
    chain = sensor_on_target(s_in_a.H_a_s, key_s.H_a_k, g_in_a.H, key_g.H_a_k)
    proc.log("result", f"{robot}.chain", H_k_s=chain.H_k_s, H_k_g=chain.H_k_g, H_g_s=chain.H_g_s)

    await proc.ask(
        f"{robot}.mount_target",
        f"Mount the target on the rod of {robot}",
        {"do": "mount", "robot": robot, "tool": "target"},
    )
    postures: dict[str, Any] = {}
    for posture in cell.posed_postures(robot):
        try:
            await ins.motion[robot].move_to(posture, MOVE_TIMEOUT_S)
        except DeviceError as exc:
            raise CalibrationError(f"{robot}: move to posture {posture}: {exc}") from None
        ins.counts["moves"] += 1
        frame = await target_nests_by_tracker(proc, ins, cell, robot, posture)
        H_w_s = posture_transform(H_w_t, frame.H, chain.H_g_s)
        postures[str(posture)] = {
            "H_t_g": frame.H,
            "H_w_s": H_w_s,
            "nest_residuals_mm": frame.residuals_mm,
        }
        proc.log("result", f"{robot}.posture{posture}", H_w_s=H_w_s, rms_mm=frame.rms_mm)
    await proc.ask(
        f"{robot}.mount_sensor",
        f"Mount the sensor back on the rod of {robot}",
        {"do": "mount", "robot": robot, "tool": "sensor"},
    )
    return jsonable(
        {
            "H_a_s": s_in_a.H_a_s,
            "plate_residuals_mm": s_in_a.residuals_mm,
            "H_a_k_sensor": key_s.H_a_k,
            "H_a_g": g_in_a.H,
            "arm_nest_residuals_mm": g_in_a.residuals_mm,
            "H_a_k_target": key_g.H_a_k,
            "H_k_s": chain.H_k_s,
            "H_k_g": chain.H_k_g,
            "H_g_s": chain.H_g_s,
            "postures": postures,
        }
    )


async def calibrate_method1(
    proc: Procedure, ins: Instruments, cell: CellData, robots: list[str]
) -> dict[str, Any]:
    """Run method 1 for `robots`; returns the complete record (not yet stored)."""
    unknown = [r for r in robots if r not in cell.postures]
    if unknown:
        raise CalibrationError(f"calibrate: unknown robot(s) {unknown}")
    body = await measure_body_frame(proc, ins, cell)
    per_robot = {}
    for r in robots:
        async with ins.away(r):
            per_robot[r] = await calibrate_robot(proc, ins, cell, r, body.H)
    record = {
        "method": "posture",
        "H_w_t": jsonable(body.H),
        "fiducial_residuals_mm": body.residuals_mm,
        "robots": per_robot,
        "workload": dict(ins.counts),
        "events": proc.events,
    }
    # a few seconds of fits (the key frames' Monte Carlo): off the event loop
    record["covariance"] = jsonable(await asyncio.to_thread(method1_covariances, record, cell))
    return record
