"""The guided procedures of method 2 ("kinematic") and 2c ("kinematic_compensated").

See `method2`, `base_frame`, `handeye` and `station.kinematics.identify` for the mathematics.
The robot moves by posture number only (its programs live in the controller);
`config/calibration_postures.toml` (`CalibrationPostures`) says which numbers serve which step.
At every posture the joints are read over CAN; nothing here knows the joint values taught.

Method 2, per robot, after the body fiducials (H_w_t):
1. base frame: the SMR in the flange holder, the robot runs the joint-1 sweep and then the
   joint-2 sweep, one tracker shot per posture -> H_t_b (circle-point analysis);
2. hand-eye by the target chain: at the calibration posture the target is fixed on its stand
   in the sensor's view; one image (H_s_g), the arm probes the target's SMRs (H_a_g) and the
   rod's flange-end pin-hole key (H_a_f) -> H_f_s; the target goes back to the bench;
3. H_w_b = H_w_t · H_t_b with the nominal model.
Method 2c, per robot, after the fiducials:
1. campaign: the target on the rod, the SMR in its campaign nest; one tracker shot per campaign
   posture -> identified model, H_t_b' (the condition number of the joints read is reported);
2. hand-eye against the identified flange: at K measuring postures spread over the program the
   target is fixed on its stand, one image and the tracker on its nests, then it is taken off
   before the robot moves on -> H_f'_s.
The record holds per robot a `Method2Calibration` (`calibration`) that the daemon measures with.

Validation: a sweep whose other joints move or whose joint turns less than the base frame's
shortest arc, a campaign the tracker cannot identify or whose residual is over its limit, and a
hand-eye whose placements disagree end the procedure (redoing them cannot help); an image that
misses a sphere or fits the target badly is asked again (the target re-placed), so is a tracker
shot that fails.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from drivers.can_joints.interface import settled_joints
from drivers.errors import DeviceError
from station.calibration.artefacts import probed_sphere
from station.calibration.base_frame import (
    HOLD_TOL_RAD,
    MIN_ARC_DEG,
    BaseFrame,
    base_frame_from_sweeps,
)
from station.calibration.campaign import condition_number, identification_jacobian
from station.calibration.cell import (
    MOVE_TIMEOUT_S,
    CellData,
    measure_body_frame,
    target_nests_by_tracker,
)
from station.calibration.covariance import fiducial_covariance, method2c_covariance
from station.calibration.errors import CalibrationError
from station.calibration.handeye import (
    handeye_identified_flange,
    handeye_target_chain,
    match_spheres,
    target_in_sensor,
)
from station.calibration.instruments import (
    SPHERE_POINTS,
    Instruments,
    arm_key,
    arm_points,
    tracker_shot,
)
from station.calibration.method1 import target_in_arm
from station.calibration.method2 import Method2Calibration
from station.calibration.procedure import Procedure, StepFailed, jsonable
from station.calibration.tracker_frames import RegisteredFrame
from station.config.calibration_postures import CalibrationPostures
from station.geometry import invert
from station.kinematics import IdentificationError, RobotModel, fk_batch

if TYPE_CHECKING:  # the module imports scipy: loaded on first use
    from station.kinematics.identification import IdentificationResult

JOINTS_TIMEOUT_S = 5.0


def _needs(cell: CellData, robot: str) -> tuple[CalibrationPostures, RobotModel]:
    if cell.calibration_postures is None:
        raise CalibrationError(
            "kinematic calibration: no calibration postures (calibration_postures_file is not "
            "set in the station config)"
        )
    if robot not in cell.models:
        raise CalibrationError(f"kinematic calibration: no robot model for {robot}")
    nests = list(cell.artefacts.target.nests())
    if cell.calibration_postures.campaign_nest not in nests:
        raise CalibrationError(
            f"campaign_nest: {cell.calibration_postures.campaign_nest!r} is not a target nest "
            f"({', '.join(nests)})"
        )
    return cell.calibration_postures, cell.models[robot]


async def move_and_read(ins: Instruments, robot: str, posture: int) -> np.ndarray:
    """Move `robot` to `posture`, then the settled joints read over CAN (controller, rad)."""
    try:
        await ins.motion[robot].move_to(posture, MOVE_TIMEOUT_S)
    except DeviceError as exc:
        raise CalibrationError(f"{robot}: move to posture {posture}: {exc}") from None
    t_in_position = time.time()
    ins.counts["moves"] += 1
    reader = ins.joints.get(robot)
    if reader is None:
        raise CalibrationError(f"{robot}: no joint readout among the instruments")
    try:
        joints = await settled_joints(reader, t_in_position, JOINTS_TIMEOUT_S)
    except DeviceError as exc:
        raise CalibrationError(f"{robot}: joints at posture {posture}: {exc}") from None
    return np.array(joints.q_rad, dtype=float)


def _check_sweep(
    robot: str, joint: int, numbers: list[int], Q_ctrl: np.ndarray, model: RobotModel
) -> None:
    """A sweep must turn `joint` alone, over at least the shortest arc (else: fix the program)."""
    span = np.ptp(Q_ctrl, axis=0)
    where = f"{robot}: postures {numbers[0]}-{numbers[-1]} (joint {joint + 1} sweep)"
    for k in range(Q_ctrl.shape[1]):
        if k != joint and span[k] > HOLD_TOL_RAD:
            raise StepFailed(
                f"{where}: joint {k + 1} moves by {np.degrees(span[k]):.3f}° during the sweep "
                f"(hold limit {np.degrees(HOLD_TOL_RAD):g}°): not a single-joint sweep"
            )
    turned = float(np.degrees(np.ptp(model.joints_from_controller(Q_ctrl)[:, joint])))
    if turned < MIN_ARC_DEG:
        raise StepFailed(
            f"{where}: joint {joint + 1} turns over {turned:.2f}° only, below {MIN_ARC_DEG:g}°: "
            "arc too short to fix the axis; teach a wider sweep"
        )


async def measure_base_frame(
    proc: Procedure, ins: Instruments, cell: CellData, robot: str
) -> BaseFrame:
    """H_t_b by circle-point analysis from the joint-1 and joint-2 sweeps (SMR on the flange)."""
    cp, model = _needs(cell, robot)
    await proc.ask(
        f"{robot}.base.smr",
        f"Put the SMR in the flange holder of {robot} (it stays there for both sweeps)",
        {"do": "place_smr", "location": ["flange", robot]},
        "tracker",
    )

    async def attempt() -> BaseFrame:
        sweeps = []
        for joint, postures in ((0, cp.joint1_sweep), (1, cp.joint2_sweep)):
            numbers = postures.numbers()
            Q, P = [], []
            for n in numbers:
                Q.append(await move_and_read(ins, robot, n))
                P.append(await tracker_shot(proc, ins, f"{robot}.base.joint{joint + 1}.{n}"))
            Q_arr = np.array(Q)
            _check_sweep(robot, joint, numbers, Q_arr, model)
            sweeps.append((Q_arr, np.array(P)))
        return base_frame_from_sweeps(model, *sweeps[0], *sweeps[1])

    frame = await proc.retry(f"{robot}.base", attempt)
    proc.log("result", f"{robot}.base", **frame.to_dict())
    return frame


async def target_in_view(
    proc: Procedure, ins: Instruments, cell: CellData, robot: str, step: str
) -> RegisteredFrame:
    """Ask for the target on its stand in the sensor's view; H_s_g from one image (a miss or a
    bad fit: the target is placed again)."""
    cp, art = cell.calibration_postures, cell.artefacts
    assert cp is not None
    sensor = cell.sensors[robot]
    spheres = {f"S{i + 1}": np.array(c) for i, c in enumerate(art.target.spheres_g_mm)}

    async def attempt() -> RegisteredFrame:
        await proc.ask(
            f"{step}.stand",
            f"Fix the target on its stand in the view of the sensor of {robot}",
            {"do": "target_on_stand", "robot": robot},
        )
        try:
            frame = await ins.cameras[robot].capture(
                exposure_us=sensor.exposure.calibration_exposure_us
            )
        except DeviceError as exc:
            raise CalibrationError(f"{step}: camera of {robot}: {exc}") from None
        ins.counts["images"] += 1
        from station.vision.sphere import measure_spheres  # scipy.sparse/spatial: on first use

        results = measure_spheres(frame.image, sensor, art.target.sphere_radius_mm, len(spheres))
        failed = [r.quality for r in results if not r.ok]
        if failed:
            q = failed[0]
            raise CalibrationError(f"{step}: sensor of {robot}: {q.reason}: {q.detail}")
        named = match_spheres([r.centre_s_mm for r in results], spheres, cp.target_view_s_g.H)  # type: ignore[misc]  # all ok: centres set
        seen = target_in_sensor(spheres, named, art.limits.sensor_sphere_registration_rms_mm)
        proc.log("sensor", step, centres_s_mm=named, sequence=frame.sequence, H_s_g=seen.H)
        return seen

    return await proc.retry(step, attempt)


async def clear_stand(proc: Procedure, robot: str, step: str) -> None:
    """The target off its stand (back on the bench) before the robot moves on."""
    await proc.ask(
        f"{step}.clear",
        f"Take the target off its stand in front of {robot} and lay it on the bench",
        {"do": "target_to_bench"},
    )


async def target_by_arm(
    proc: Procedure, ins: Instruments, cell: CellData, robot: str
) -> RegisteredFrame:
    """H_a_g: the arm probes the SMRs seated in the target's nests (all again on a bad fit; not
    `arm_sphere`, whose own retry nested in this one would reset its attempt count)."""
    art = cell.artefacts
    nests = art.target.nests()

    async def attempt() -> RegisteredFrame:
        centres = {}
        for j, name in enumerate(nests):
            step = f"{robot}.handeye.arm.{name}"
            P, r = await arm_points(
                proc,
                ins,
                step,
                f"Probe the SMR seated in target nest {name} with {SPHERE_POINTS} points "
                "spread over its upper half",
                ["target_smr", str(j)],
                SPHERE_POINTS,
            )
            s = probed_sphere(
                P, r, art.target.smr_radius_mm, name=step, rms_limit_mm=art.limits.arm_sphere_rms_mm
            )
            centres[name] = s.centre_mm
        return target_in_arm(nests, centres, art.limits.nest_residual_mm)

    return await proc.retry(f"{robot}.handeye.arm", attempt)


async def handeye_by_target_chain(
    proc: Procedure, ins: Instruments, cell: CellData, robot: str
) -> tuple[np.ndarray, dict[str, Any]]:
    """H_f_s = inv(H_a_f) · H_a_g · inv(H_s_g) at the calibration posture, no robot motion."""
    cp, _ = _needs(cell, robot)
    await move_and_read(ins, robot, cp.calibration_posture)
    seen = await target_in_view(proc, ins, cell, robot, f"{robot}.handeye.sensor")
    await proc.ask(
        f"{robot}.arm",
        f"Set the measuring arm up at the calibration site of {robot}",
        {"do": "move_arm", "robot": robot},
        "arm",
    )
    g_in_a = await target_by_arm(proc, ins, cell, robot)
    key_f = await arm_key(
        proc, ins, f"{robot}.key_rod", "rod", robot, cell.artefacts.limits.key_max_x_uncertainty_deg
    )
    await clear_stand(proc, robot, f"{robot}.handeye")
    H_f_s = handeye_target_chain(key_f.H_a_k, g_in_a.H, seen.H)
    proc.log("result", f"{robot}.handeye", H_f_s=H_f_s)
    return H_f_s, {
        "H_s_g": seen.H,
        "sensor_residuals_mm": seen.residuals_mm,
        "H_a_g": g_in_a.H,
        "nest_residuals_mm": g_in_a.residuals_mm,
        "H_a_f": key_f.H_a_k,
        "key_x_uncertainty_deg": key_f.x_uncertainty_deg,
    }


async def calibrate_robot_kinematic(
    proc: Procedure, ins: Instruments, cell: CellData, robot: str, H_w_t: np.ndarray
) -> dict[str, Any]:
    """Method 2 for one robot: base frame, target-chain hand-eye, nominal model."""
    _, model = _needs(cell, robot)
    base = await measure_base_frame(proc, ins, cell, robot)
    H_f_s, chain = await handeye_by_target_chain(proc, ins, cell, robot)
    cal = Method2Calibration(
        robot, H_w_t @ base.H_t_b, H_f_s, model, "nominal", info={"base_frame": base.to_dict()}
    )
    return jsonable({"calibration": cal.to_dict(), "H_t_b": base.H_t_b, "handeye": chain})


async def identify_by_campaign(
    proc: Procedure, ins: Instruments, cell: CellData, robot: str
) -> tuple[IdentificationResult, float]:
    """The campaign: target on the rod, SMR in its nest, one shot per campaign posture, then
    the kinematic identification (condition number of the joints read reported)."""
    cp, model = _needs(cell, robot)
    nests = list(cell.artefacts.target.nests())
    await proc.ask(
        f"{robot}.campaign.mount",
        f"Mount the target on the rod of {robot}",
        {"do": "mount", "robot": robot, "tool": "target"},
    )
    await proc.ask(
        f"{robot}.campaign.smr",
        f"Place the SMR in target nest {cp.campaign_nest} (it stays there for the campaign)",
        {"do": "place_smr", "location": ["target_nest", str(nests.index(cp.campaign_nest))]},
        "tracker",
    )
    Q, P = [], []
    for n in cp.campaign.numbers():
        Q.append(await move_and_read(ins, robot, n))
        step = f"{robot}.campaign.{n}"
        P.append(await proc.retry(step, functools.partial(tracker_shot, proc, ins, step)))
    Q_model = model.joints_from_controller(np.array(Q))
    from station.kinematics import identify, select_parameters  # scipy.optimize: on first use

    free, _ = select_parameters(model)
    J = identification_jacobian(model, Q_model, np.array(cp.campaign_smr_f_mm))[:, :, free]
    cond = condition_number(J)
    try:
        ident = identify(model, Q_model, np.array(P), smr_guess_mm=cp.campaign_smr_f_mm)
    except IdentificationError as exc:
        raise StepFailed(f"{robot}.campaign: identification: {exc}") from None
    rep = ident.report
    if rep.residual_rms_mm > cp.max_identification_rms_mm:
        raise StepFailed(
            f"{robot}.campaign: identification residual RMS {rep.residual_rms_mm:.4f} mm over "
            f"the limit {cp.max_identification_rms_mm:g} mm (max {rep.residual_max_mm:.4f} mm): "
            "SMR knocked, target loose on the rod, or the robot moved its base"
        )
    proc.log(
        "result",
        f"{robot}.campaign",
        poses=len(Q),
        campaign_condition_number=cond,
        identification=rep.to_dict(),
    )
    await proc.ask(
        f"{robot}.campaign.unmount",
        f"Mount the sensor back on the rod of {robot}",
        {"do": "mount", "robot": robot, "tool": "sensor"},
    )
    return ident, cond


async def calibrate_robot_compensated(
    proc: Procedure, ins: Instruments, cell: CellData, robot: str, H_w_t: np.ndarray
) -> dict[str, Any]:
    """Method 2c for one robot: campaign, identification, hand-eye on the identified flange."""
    cp, _ = _needs(cell, robot)
    ident, cond = await identify_by_campaign(proc, ins, cell, robot)
    program = cell.postures[robot]
    if not program:
        raise CalibrationError(f"{robot}: no measuring postures for the hand-eye placements")
    k = min(cp.handeye_placements, len(program))
    picks = [program[i] for i in np.linspace(0, len(program) - 1, k).round().astype(int)]
    H_b_f, H_t_s, placements = [], [], []
    for posture in picks:
        q = await move_and_read(ins, robot, posture)
        step = f"{robot}.handeye.posture{posture}"
        seen = await target_in_view(proc, ins, cell, robot, step)
        nests = await target_nests_by_tracker(proc, ins, cell, robot, posture)
        await clear_stand(proc, robot, step)
        H_t_s.append(nests.H @ invert(seen.H))
        H_b_f.append(fk_batch(ident.model, ident.model.joints_from_controller(q)[None])[0])
        placements.append({"posture": posture, "q_ctrl_rad": q, "H_s_g": seen.H, "H_t_g": nests.H})
    p_cross_s, _ = cell.sensors[robot].laser_axis
    try:
        H_f_s, flange = handeye_identified_flange(ident.H_t_b, H_b_f, H_t_s, about_x_mm=p_cross_s)
    except CalibrationError as exc:
        raise StepFailed(f"{robot}.handeye: {exc}") from None
    proc.log(
        "result",
        f"{robot}.handeye",
        H_f_s=H_f_s,
        spread_max_mm=flange.spread_max_mm,
        spread_max_deg=flange.spread_max_deg,
    )
    info = {
        "campaign_condition_number": cond,
        "identification": ident.report.to_dict(),
        "handeye_spread_max_mm": flange.spread_max_mm,
        "handeye_spread_max_deg": flange.spread_max_deg,
    }
    each_f_s = [invert(ident.H_t_b @ Hf) @ Hs for Hf, Hs in zip(H_b_f, H_t_s, strict=True)]
    campaign = [
        e
        for e in proc.events
        if e["kind"] == "tracker" and e["step"].startswith(f"{robot}.campaign.")
    ]
    covariance = method2c_covariance(
        ident, H_f_s, each_f_s, p_cross_s, [float(np.mean(e["std_mm"])) for e in campaign]
    )
    cal = Method2Calibration(
        robot,
        H_w_t @ ident.H_t_b,
        H_f_s,
        ident.model,
        "identified",
        info=jsonable(info),
        covariance=jsonable(covariance),
    )
    return jsonable({"calibration": cal.to_dict(), "H_t_b": ident.H_t_b, "placements": placements})


RobotStep = Callable[[Procedure, Instruments, CellData, str, np.ndarray], Awaitable[dict[str, Any]]]


async def _calibrate(
    method: str,
    per_robot: RobotStep,
    proc: Procedure,
    ins: Instruments,
    cell: CellData,
    robots: list[str],
) -> dict[str, Any]:
    unknown = [r for r in robots if r not in cell.postures]
    if unknown:
        raise CalibrationError(f"calibrate: unknown robot(s) {unknown}")
    for r in robots:
        _needs(cell, r)
    body = await measure_body_frame(proc, ins, cell)
    results = {}
    for r in robots:
        async with ins.away(r):
            results[r] = await per_robot(proc, ins, cell, r, body.H)
    if method == "kinematic_compensated":
        cov_w_t = jsonable(fiducial_covariance(body.H, body.residuals_mm, cell))
        for r in robots:
            results[r]["calibration"]["covariance"]["fiducials_w_t"] = cov_w_t
    return {
        "method": method,
        "H_w_t": jsonable(body.H),
        "fiducial_residuals_mm": body.residuals_mm,
        "robots": results,
        "workload": dict(ins.counts),
        "events": proc.events,
    }


async def calibrate_kinematic(
    proc: Procedure, ins: Instruments, cell: CellData, robots: list[str]
) -> dict[str, Any]:
    """Method 2 for `robots`; returns the complete record (not yet stored)."""
    return await _calibrate("kinematic", calibrate_robot_kinematic, proc, ins, cell, robots)


async def calibrate_kinematic_compensated(
    proc: Procedure, ins: Instruments, cell: CellData, robots: list[str]
) -> dict[str, Any]:
    """Method 2c for `robots`; returns the complete record (not yet stored)."""
    return await _calibrate(
        "kinematic_compensated", calibrate_robot_compensated, proc, ins, cell, robots
    )
