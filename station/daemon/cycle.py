"""The measurement cycle: PLC handshake, four robots concurrently, one result per body.

Per posture: move, settle, read joints, capture, measure, transform into W with the robot's
active calibration, compare with nominal. A device fault after the configured retries marks the
robot's affected features NOT_MEASURED with the fault; the cycle always ends with a complete
result (every feature present, measured or with its reason).
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from drivers.can_joints.interface import settled_joints
from drivers.errors import DeviceError
from drivers.plc.interface import LinePlc
from drivers.plc.registers import LineStatus, StationState
from station.assembly import RobotSetup
from station.calibration.errors import CalibrationError
from station.clock import utc_now
from station.config import CycleSection
from station.devices import StationDrivers
from station.features import Feature, FeatureList
from station.measurement import at_reference, measure_feature, not_measured, verdict
from station.outage import Outage, through_outage
from station.quality.thermal import Compensation, Temperatures

if TYPE_CHECKING:
    from station.daemon.vision import VisionPool
    from station.sequencer.guard import ZoneGuard

log = logging.getLogger(__name__)


Progress = Callable[[dict[str, Any]], None]


async def _vision(
    pool: VisionPool | None, setup: RobotSetup, frame: Any, feature: Feature, H_w_s: Any
) -> dict[str, Any]:
    """`measure_feature` on the daemon's vision pool (a thread when there is none)."""
    if pool is None:
        return await asyncio.to_thread(
            measure_feature, frame.image, setup.sensor, feature, H_w_s, setup.calibration
        )
    return await pool.measure(
        feature.robot, frame.image, feature, H_w_s, setup.calibration, setup.sensor
    )


async def _measure_posture(
    setup: RobotSetup,
    feature: Feature,
    cfg: CycleSection,
    outage: Outage,
    pool: VisionPool | None = None,
) -> dict[str, Any]:
    """One feature, with retries on device faults (each attempt first rides out a lost link
    of the robot's devices, see `Outage`); never raises for a device or vision fault."""
    if setup.poses is None:
        return not_measured(
            feature, setup.unusable or f"robot {feature.robot} has no active calibration"
        )
    last = ""
    for attempt in range(cfg.retries + 1):
        gone = await outage.ride_out()
        if gone:
            log.warning(
                "%s attempt %d: %s not back within %g s",
                feature.name,
                attempt + 1,
                ", ".join(gone),
                cfg.outage_ride_through_s,
            )
        try:
            t0 = time.perf_counter()
            await setup.drivers.motion.move_to(feature.posture, cfg.move_timeout_s)
            if cfg.settle_s:
                await asyncio.sleep(cfg.settle_s)
            t1 = time.perf_counter()
            joints = await settled_joints(setup.drivers.joints, time.time(), cfg.capture_timeout_s)
            t2 = time.perf_counter()
            frame = await setup.drivers.camera.capture(
                cfg.capture_timeout_s, setup.sensor.exposure.exposure_us
            )
            t3 = time.perf_counter()
            H_w_s = setup.poses(feature.posture, joints.q_rad)
            result = await _vision(pool, setup, frame, feature, H_w_s)
            t4 = time.perf_counter()
            if setup.uncertainty is not None:  # U95 (issue 17, station/quality), off the loop
                result.update(
                    await asyncio.to_thread(
                        setup.uncertainty.feature, feature, H_w_s, joints.q_rad, result
                    )
                )
            result["joints_deg"] = joints.q_deg.tolist()
            # move: the robot's motion and settling; capture: the camera's exposure and
            # transfer; joints + vision: the station's own work on this posture
            result["timing_ms"] = {
                "move": 1e3 * (t1 - t0),
                "joints": 1e3 * (t2 - t1),
                "capture": 1e3 * (t3 - t2),
                "vision": 1e3 * (t4 - t3),
                "uncertainty": 1e3 * (time.perf_counter() - t4),
            }
            return result
        except DeviceError as exc:
            last = str(exc)
            log.warning("%s attempt %d: %s", feature.name, attempt + 1, exc)
        except CalibrationError as exc:
            return not_measured(feature, str(exc), calibration=setup.calibration)
    return not_measured(
        feature,
        f"device fault after {cfg.retries + 1} attempts: {last}",
        calibration=setup.calibration,
    )


async def measure_robot(
    setup: RobotSetup,
    features: list[Feature],
    cfg: CycleSection,
    report: Callable[[dict[str, Any]], None],
    pool: VisionPool | None = None,
    guard: ZoneGuard | None = None,
) -> list[dict[str, Any]]:
    """One robot's features in posture order (the guard's order when it has one for the
    robot), each reported as it is done; with a guard, the zones of each move taken before it
    and given back after the posture, and every zone given back when the robot ends."""
    d = setup.drivers
    outage = Outage([d.motion, d.joints, d.camera], cfg.outage_ride_through_s)
    if guard is None:
        return [await _posture_reported(setup, f, cfg, outage, pool, report) for f in features]
    robot = features[0].robot if features else ""
    out = []
    try:
        for feature in guard.order(robot, features):
            await guard.before_move(robot, feature.posture)
            out.append(await _posture_reported(setup, feature, cfg, outage, pool, report))
            guard.after_move(robot, feature.posture)
    finally:
        guard.give_all(robot)
    return out


async def _posture_reported(
    setup: RobotSetup,
    feature: Feature,
    cfg: CycleSection,
    outage: Outage,
    pool: VisionPool | None,
    report: Callable[[dict[str, Any]], None],
) -> dict[str, Any]:
    result = await _measure_posture(setup, feature, cfg, outage, pool)
    report(result)
    return result


async def accept_body(
    plc: LinePlc, cfg: CycleSection, body_id_override: str | None = None
) -> tuple[str, LineStatus]:
    """The station side of the PLC handshake up to measuring: ready, wait for a clamped and
    identified body, busy (each step rides out a short PLC outage). Returns (body id, the line
    status that presented it)."""
    outage = Outage([plc], cfg.outage_ride_through_s)
    await through_outage(outage, "set READY", lambda: plc.set_state(StationState.READY))
    line = await through_outage(
        outage, "wait for a body", lambda: plc.wait_for_body(cfg.body_timeout_s)
    )
    body_id = body_id_override or line.body_id or f"body-{line.body_seq}"
    await through_outage(outage, "set BUSY", lambda: plc.set_state(StationState.BUSY))
    return body_id, line


async def read_temperatures(plc: LinePlc) -> Temperatures:
    """Cell air and body temperature from the PLC; both None (uncompensated results, logged)
    when the PLC does not answer."""
    try:
        t = await plc.read_temperatures()
    except DeviceError as exc:
        log.warning("no temperatures from the PLC: %s", exc)
        return Temperatures(None, None)
    return Temperatures(t.cell_c, t.body_c)


async def measure_body(
    station_id: str,
    cycle: int,
    body_id: str,
    body_seq: int,
    features: FeatureList,
    robots: dict[str, RobotSetup],
    cfg: CycleSection,
    progress: Progress,
    pool: VisionPool | None = None,
    guard: ZoneGuard | None = None,
    thermal: tuple[Compensation, Temperatures] | None = None,
) -> dict[str, Any]:
    """Every feature of the body, the robots concurrently (zones between neighbours held
    through `guard`), their images measured on `pool`; the complete result (every feature
    present, measured or with its reason). thermal: the compensation and the PLC's
    temperatures; every feature then states its temperature and, when compensated, is
    reported at the reference temperature (`station.measurement.at_reference`), and each
    robot measures with its calibration at the cell temperature (`RobotSetup.at`)."""
    started = utc_now()
    if thermal is not None:  # the robots' calibrations at the cell temperature
        robots = {name: setup.at(thermal[1]) for name, setup in robots.items()}
    total = len(features.features)
    done = 0

    def report(result: dict[str, Any]) -> None:
        nonlocal done
        if thermal is not None:
            result.update(at_reference(result, features.by_id[result["id"]], *thermal))
        done += 1
        progress(
            {
                "kind": "feature",
                "cycle": cycle,
                "body_id": body_id,
                "done": done,
                "total": total,
                "feature": result,
            }
        )

    tasks = [
        measure_robot(robots[name], features.for_robot(name), cfg, report, pool, guard)
        for name in robots
    ]
    per_robot = await asyncio.gather(*tasks)
    measured = {f["id"]: f for run in per_robot for f in run}
    # features of robots the station does not run are reported, not dropped
    results = [
        measured.get(f.id) or not_measured(f, f"robot {f.robot} is not in this station")
        for f in features.features
    ]
    if thermal is not None:
        results = [
            r if "temperature" in r else at_reference(r, f, *thermal)
            for r, f in zip(results, features.features, strict=True)
        ]
    temperature = None if thermal is None else thermal[0].statement(thermal[1])
    return {
        "schema": 1,
        "result_id": f"{station_id}-{cycle:06d}-{body_id}",
        "station": station_id,
        "cycle": cycle,
        "body_id": body_id,
        "body_seq": body_seq,
        "started": started,
        "finished": utc_now(),
        "verdict": verdict(results),
        "temperature": temperature,
        "features": results,
    }


async def run_cycle(
    station_id: str,
    cycle: int,
    drivers: StationDrivers,
    features: FeatureList,
    robots: dict[str, RobotSetup],
    cfg: CycleSection,
    progress: Progress,
    body_id_override: str | None = None,
    on_body: Callable[[str], None] | None = None,
    compensation: Compensation | None = None,
    guard: ZoneGuard | None = None,
) -> tuple[dict[str, Any], int]:
    """`accept_body` then `measure_body` (for the benches; the daemon runs `CycleRun`);
    returns (complete result, PLC body sequence number). The caller commits the result, then
    reports it to the PLC (`finish_body`). compensation: results at its reference temperature
    from the PLC's temperatures read once the body is clamped. guard: the zones between
    neighbouring robots, as the daemon's cycle holds them."""
    body_id, line = await accept_body(drivers.plc, cfg, body_id_override)
    if on_body is not None:
        on_body(body_id)
    thermal = None
    if compensation is not None:
        thermal = (compensation, await read_temperatures(drivers.plc))
    result = await measure_body(
        station_id,
        cycle,
        body_id,
        line.body_seq,
        features,
        robots,
        cfg,
        progress,
        guard=guard,
        thermal=thermal,
    )
    return result, line.body_seq


async def finish_body(drivers: StationDrivers, body_seq: int, ok: bool, cfg: CycleSection) -> None:
    """Report the result to the PLC and wait until the body has left the station (at most
    `release_timeout_s`: a release that does not come is a DeviceTimeout naming the body).
    Both ride out a short PLC outage, so station and PLC agree on the body's result."""
    plc = drivers.plc
    outage = Outage([plc], cfg.outage_ride_through_s)
    await through_outage(
        outage, f"result for body {body_seq}", lambda: plc.report_result(body_seq, ok)
    )
    await through_outage(
        outage,
        f"release of body {body_seq}",
        lambda: plc.wait_released(body_seq, cfg.release_timeout_s),
    )
