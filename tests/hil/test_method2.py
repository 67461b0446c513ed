"""Methods 2 and 2c on the simulated cell, through the real drivers and sim devices.

The robot moves by posture number (calibration postures of `config/calibration_postures.toml`,
taught in the sim controllers from `config/sim/programs.toml`); the joints are read over CAN
(socketcand). Scored against the world's truth at a few measuring postures: the feature point
200 mm in front of the sensor, mapped by the daemon's pose source (`pose_source`) from the
stored record and the joints read there, against the true sensor pose.

Bounds:
- method 2 is limited by the nominal DH table (docs/architecture.md, method 2; the realistic
  world's link errors, ±1 mm / ±0.05°, give 2-3.5 mm at the sensor): its error must stay within
  0.5 mm of the nominal model's own error with the TRUE base and hand-eye at the same posture
  (the base frame and the target chain add ~0.1-0.3 mm, bench_method2);
  base Z0 within 0.02° of the true joint-1 axis (0.002-0.004° measured); hand-eye within
  0.3 mm / 0.2° of the truth (0.07-0.13 mm / 0.03-0.07° measured);
- method 2c: the issue's goal, 0.2 mm at every scored posture. On the realistic world the model
  misses transmission error, backlash, link bending and thermal drift (together 0.03-0.08 mm at
  the flange, config/sim/world.toml) on top of repeatability and tracker noise; measured 0.05-0.08
  mm at the four scored postures (2026-12-16), paper_tables 0.17 mm max over all 69 features.
"""

from __future__ import annotations

import asyncio
import dataclasses
import time

import numpy as np
import pytest

from drivers.can_joints.assembler import JointVector
from drivers.can_joints.codec import SW_TARGET_REACHED
from drivers.can_joints.interface import settled_joints
from drivers.errors import DeviceTimeout
from sim_devices.cell import SimCell
from sim_devices.operator import SimOperator
from station.assembly import Station
from station.calibration.cell import NEST_SHOTS, CellData
from station.calibration.errors import CalibrationError
from station.calibration.instruments import Instruments
from station.calibration.method2_procedure import (
    calibrate_kinematic,
    calibrate_kinematic_compensated,
    handeye_by_target_chain,
)
from station.calibration.methods import pose_source, run_calibration
from station.calibration.procedure import Procedure, StepFailed
from station.config import ConfigError, read_toml
from station.config.calibration_postures import (
    CalibrationPostures,
    PostureRange,
    load_calibration_postures,
)
from station.geometry import invert, pose_difference, transform_points
from station.hmi.pictures import OUT as PICTURES
from station.kinematics import fk_batch
from station.kinematics.robot_model import load_robot_model
from station.tools.cell_layout import load_cell_layout
from station.tools.offline_programming import make_calibration_programs, make_programs
from tests.hil.conftest import CONFIG, WORLD

CP_FILE = CONFIG / "calibration_postures.toml"
ROBOT = "r1"
SCORED = 4  # measuring postures scored, spread over the program
P_S = np.array([0.0, 0.0, 200.0])  # the feature point: on the optical axis


def cell_data(station: Station, postures: CalibrationPostures | None = None) -> CellData:
    """The station's cell, with other calibration postures if given."""
    if postures is None:
        return station.cell
    return dataclasses.replace(station.cell, calibration_postures=postures)


async def score(
    cell: SimCell, ins: Instruments, record: dict, postures: list[int]
) -> tuple[list, list]:
    """Per posture: (error of the record's pose, error of the nominal model with the true
    base and hand-eye) at the feature point, mm; the joints read over CAN."""
    world = cell.world
    truth = world.robots[ROBOT].truth
    H_f_s_true = invert(world.H_w_f(ROBOT)) @ world.H_w_s(ROBOT)
    source = pose_source(ROBOT, record)
    errors, model_only = [], []
    for posture in postures:
        await ins.motion[ROBOT].move_to(posture, 30.0)
        q = (await settled_joints(ins.joints[ROBOT], time.time(), 5.0)).q_rad
        H_true = world.H_w_s(ROBOT)
        p_true = transform_points(H_true, P_S)
        errors.append(float(np.linalg.norm(transform_points(source(posture, q), P_S) - p_true)))
        nominal = load_robot_model(CONFIG / "robots" / "up50n.toml")
        H_nom = truth.H_w_b @ fk_batch(nominal, nominal.joints_from_controller(q)[None])[0]
        model_only.append(float(np.linalg.norm(transform_points(H_nom @ H_f_s_true, P_S) - p_true)))
    return errors, model_only


def spread(postures: list[int], k: int) -> list[int]:
    return [postures[i] for i in np.linspace(0, len(postures) - 1, k).round().astype(int)]


# The world's sensors: its own units (config/sim/world.toml `sensor_truth`), calibrated first as
# a station does (with the nominal file the target spheres of the hand-eye step are off by mm;
# slow: the sensor procedure renders 30 board frames), or the per-unit sensor term switched off
# (`[sensor_units] enabled = false`: every sensor its nominal file; the default suite).
SENSOR_WORLDS = [
    pytest.param(False, id="sensor-units-off"),
    pytest.param(
        True, id="own-sensor-units-calibrated", marks=[pytest.mark.slow, pytest.mark.timeout(1500)]
    ),
]


@pytest.mark.parametrize("sensor_units", SENSOR_WORLDS)
def test_method2_and_2c_through_the_drivers(sim_station, sensor_units):
    asyncio.run(asyncio.wait_for(_accuracy(sim_station, sensor_units), 900))


async def _accuracy(sim_station, sensor_units):
    async with sim_station([ROBOT], sensor_units=sensor_units) as (cell, station):
        ins = station.instruments()
        if sensor_units:
            proc = Procedure("test-sensor", SimOperator(cell))
            sensor = await run_calibration("sensor", proc, ins, station.cell, [ROBOT])
            station.calibrations.add("sensor", [ROBOT], sensor)
        data = station.calibration_cell()
        scored = spread(data.postures[ROBOT], SCORED)
        world = cell.world
        truth = world.robots[ROBOT].truth

        operator = SimOperator(cell)
        rec2 = await calibrate_kinematic(Procedure("test-m2", operator), ins, data, [ROBOT])
        assert rec2["method"] == "kinematic"
        cal = rec2["robots"][ROBOT]["calibration"]
        assert cal["model_kind"] == "nominal"
        H_w_b = np.array(cal["H_w_b"])
        axis_deg = np.degrees(np.arccos(np.clip(H_w_b[:3, 2] @ truth.H_w_b[:3, 2], -1, 1)))
        await ins.motion[ROBOT].move_to(1000, 30.0)
        H_f_s_true = invert(world.H_w_f(ROBOT)) @ world.H_w_s(ROBOT)
        he_mm, he_deg = pose_difference(np.array(cal["H_f_s"]), H_f_s_true)
        err2, model_only = await score(cell, ins, rec2, scored)
        print(
            f"method 2: base Z0 {axis_deg:.4f}°, hand-eye {he_mm:.3f} mm / {he_deg:.3f}°, "
            f"errors {np.round(err2, 3)} mm (nominal model, true base and hand-eye: "
            f"{np.round(model_only, 3)} mm)"
        )
        assert axis_deg < 0.02
        assert he_mm < 0.3
        assert he_deg < 0.2
        assert all(e < m + 0.5 for e, m in zip(err2, model_only, strict=True)), (err2, model_only)
        w = rec2["workload"]
        assert w["tracker"] == 6 * NEST_SHOTS + 20  # fiducials (averaged) + two sweeps of 10
        assert w["images"] >= 1
        assert all((PICTURES / f"{p.picture}.svg").is_file() for p in operator.prompts)

        operator = SimOperator(cell)
        ins = station.instruments()  # fresh workload counts, as the daemon has per calibration
        rec2c = await calibrate_kinematic_compensated(
            Procedure("test-m2c", operator), ins, data, [ROBOT]
        )
        cal = rec2c["robots"][ROBOT]["calibration"]
        assert cal["model_kind"] == "identified"
        err2c, _ = await score(cell, ins, rec2c, scored)
        info = cal["info"]
        print(
            f"method 2c: errors {np.round(err2c, 3)} mm, campaign condition "
            f"{info['campaign_condition_number']:.1f}, identification RMS "
            f"{info['identification']['residual_rms_mm']:.4f} mm, "
            f"workload {rec2c['workload']}"
        )
        assert max(err2c) < 0.2, err2c
        assert rec2c["workload"]["arm_points"] == 0  # 2c needs no arm
        assert not any(p.action["do"] == "probe" for p in operator.prompts)
        assert all((PICTURES / f"{p.picture}.svg").is_file() for p in operator.prompts)


def test_a_sweep_where_another_joint_moves_ends_the_procedure(sim_station):
    asyncio.run(asyncio.wait_for(_bad_sweep(sim_station), 60))


async def _bad_sweep(sim_station):
    async with sim_station([ROBOT]) as (cell, station):
        ins = station.instruments()
        base = station.calibration_postures
        # the joint-2 sweep's postures given as the joint-1 sweep: joint 2 moves in it
        bad = base.model_copy(update={"joint1_sweep": PostureRange(first=1101, count=5)})
        proc = Procedure("test-bad-sweep", SimOperator(cell))
        with pytest.raises(StepFailed, match=r"joint 2 moves by .* not a single-joint sweep"):
            await calibrate_kinematic(proc, ins, cell_data(station, bad), [ROBOT])
        assert not any(e["kind"] == "rejected" for e in proc.events)  # not redone


def test_a_short_sweep_ends_the_procedure(sim_station):
    asyncio.run(asyncio.wait_for(_short_sweep(sim_station), 60))


async def _short_sweep(sim_station):
    async with sim_station([ROBOT]) as (cell, station):
        ins = station.instruments()
        base = station.calibration_postures
        # two postures 10° apart (model_copy skips the file's ≥ 5 postures rule)
        short = base.model_copy(update={"joint1_sweep": PostureRange(first=1001, count=2)})
        proc = Procedure("test-short-sweep", SimOperator(cell))
        with pytest.raises(StepFailed, match=r"joint 1 turns over 10\.0\d° only.*arc too short"):
            await calibrate_kinematic(proc, ins, cell_data(station, short), [ROBOT])


def test_calibration_postures_file_rules(tmp_path):
    text = CP_FILE.read_text()
    bad = tmp_path / "cp.toml"
    bad.write_text(text.replace("first = 1101", "first = 1005"))
    with pytest.raises(ConfigError, match=r"joint2_sweep: posture 1005 is also in joint1_sweep"):
        load_calibration_postures(bad)
    bad.write_text(text.replace("count = 10 }\njoint2", "count = 4 }\njoint2"))
    with pytest.raises(ConfigError, match=r"at least 5 postures"):
        load_calibration_postures(bad)
    bad.write_text(text.replace("first = 2001, count = 100", "first = 65500, count = 100"))
    with pytest.raises(ConfigError, match=r"campaign: .*pass 65535"):
        load_calibration_postures(bad)


def test_kinematic_methods_refuse_a_cell_without_calibration_postures(offline_station):
    data = dataclasses.replace(offline_station.cell, calibration_postures=None)
    proc = Procedure("x", SimOperator(None))  # type: ignore[arg-type]
    with pytest.raises(CalibrationError, match=r"calibration_postures_file is not set"):
        asyncio.run(calibrate_kinematic(proc, None, data, [ROBOT]))  # type: ignore[arg-type]
    assert proc.events == []


def test_calibration_postures_in_the_programs_file_are_what_the_generator_makes():
    world = load_cell_layout(WORLD)
    rows = make_calibration_programs(world, WORLD.parent, make_programs(world, WORLD.parent))
    stored = read_toml(WORLD.parent / "programs.toml")["calibration_postures"]
    assert [(r["robot"], r["posture"]) for r in rows] == [
        (s["robot"], s["posture"]) for s in stored
    ]
    for r, s in zip(rows, stored, strict=True):
        np.testing.assert_allclose(r["joints_deg"], s["joints_deg"], atol=1e-5)
    cp = load_calibration_postures(CP_FILE)
    numbers = {s["posture"] for s in stored if s["robot"] == ROBOT}
    wanted = {cp.calibration_posture}
    for r in (cp.joint1_sweep, cp.joint2_sweep, cp.campaign):
        wanted |= set(r.numbers())
    assert wanted <= numbers


def test_unknown_robot_or_nest_is_refused_before_any_prompt(offline_station):
    proc = Procedure("x", SimOperator(None))  # type: ignore[arg-type]
    with pytest.raises(CalibrationError, match=r"unknown robot\(s\) \['r9'\]"):
        asyncio.run(calibrate_kinematic_compensated(proc, None, offline_station.cell, ["r9"]))  # type: ignore[arg-type]
    data = offline_station.cell
    bad = data.calibration_postures.model_copy(update={"campaign_nest": "N9"})
    with pytest.raises(CalibrationError, match=r"campaign_nest: 'N9' is not a target nest"):
        asyncio.run(
            calibrate_kinematic_compensated(
                proc,
                None,  # type: ignore[arg-type]
                dataclasses.replace(data, calibration_postures=bad),
                [ROBOT],
            )
        )
    assert proc.events == []


def test_a_campaign_over_the_residual_limit_ends_the_procedure(sim_station):
    asyncio.run(asyncio.wait_for(_campaign_limit(sim_station), 60))


async def _campaign_limit(sim_station):
    async with sim_station([ROBOT]) as (cell, station):
        ins = station.instruments()
        base = station.calibration_postures
        tight = base.model_copy(
            update={
                "campaign": PostureRange(first=2001, count=40),
                "max_identification_rms_mm": 0.01,
            }
        )
        proc = Procedure("test-campaign", SimOperator(cell))
        with pytest.raises(
            StepFailed, match=r"identification residual RMS .* over the limit 0\.01"
        ):
            await calibrate_kinematic_compensated(proc, ins, cell_data(station, tight), [ROBOT])


class MisplacingOperator(SimOperator):
    """Lays the target on the bench instead of its stand the first time it is asked."""

    misplaced = False

    async def wait_ack(self, prompt, timeout_s):
        if prompt.action["do"] == "target_on_stand" and not self.misplaced:
            self.misplaced = True
            await self.cell.act({"do": "target_to_bench"})
            return {"by": "sim operator"}
        return await super().wait_ack(prompt, timeout_s)


def test_an_image_without_the_target_is_asked_again_with_the_reason(sim_station):
    asyncio.run(asyncio.wait_for(_misplaced(sim_station), 60))


async def _misplaced(sim_station):
    async with sim_station([ROBOT]) as (cell, station):
        ins = station.instruments()
        operator = MisplacingOperator(cell)
        proc = Procedure("test-misplaced", operator)
        data = cell_data(station)
        await cell.act({"do": "move_arm", "robot": ROBOT})
        await handeye_by_target_chain(proc, ins, data, ROBOT)
        stands = [p for p in operator.prompts if p.action["do"] == "target_on_stand"]
        assert len(stands) == 2
        assert stands[1].attempt == 2
        assert "sensor of r1" in stands[1].redo_reason
        rejected = [e for e in proc.events if e["kind"] == "rejected"]
        assert len(rejected) == 1
        assert rejected[0]["step"] == "r1.handeye.sensor"
        assert ins.counts["images"] == 2


class ScriptedJoints:
    """A joint readout that hands out prepared vectors, then times out."""

    name = "scripted_joints"

    def __init__(self, vectors: list[JointVector]) -> None:
        self.vectors = vectors

    async def next_joints(self, timeout_s: float) -> JointVector:
        if not self.vectors:
            raise DeviceTimeout(self.name, "no vector")
        return self.vectors.pop(0)


def vector(q_deg: float, t_s: float, reached: bool) -> JointVector:
    sw = 0x0037 | (SW_TARGET_REACHED if reached else 0)
    return JointVector(np.radians([q_deg] * 6), (0,) * 6, (sw,) * 6, 0, t_s, t_s, 0.0)


def test_settled_joints_skip_vectors_from_the_move_and_from_before_it():
    reader = ScriptedJoints(
        [vector(1.0, 99.0, True), vector(2.0, 100.5, False), vector(3.0, 101.0, True)]
    )
    got = asyncio.run(settled_joints(reader, 100.0, 1.0))
    assert np.degrees(got.q_rad[0]) == pytest.approx(3.0)
    with pytest.raises(DeviceTimeout):
        asyncio.run(settled_joints(ScriptedJoints([vector(2.0, 100.5, False)]), 100.0, 1.0))
