"""Method 1 on the simulated cell, through the real drivers and sim devices.

Accuracy bound (derived, per posture, evaluated at the feature point 200 mm in front of the
sensor, ~250 mm along the key axis and ~60 mm off it):
- each key frame's rotation about its z axis is known to ~0.01° (60 mm keyway, arm σ 0.0125 mm,
  48 wall points); the two keys' errors act about the key axis, so their lever is the ~60 mm
  offset of the feature point from it: ~0.015 mm together;
- the key faces' tilt (75 mm face, 30 points) ~0.003° at 250 mm: ~0.015 mm;
- the target frame from four nests 180-390 mm apart, tracker σ 0.02-0.03 mm averaged over
  NEST_SHOTS shots: ~0.01 mm;
- hidden robot repeatability and re-mount repeatability: ~0.02 mm (config/sim/world.toml: 1σ
  0.00045° per joint hidden from the encoders, ~0.02 mm at the sensor);
- the realistic world's terms that change between the calibration and the scoring visit of a
  posture: the backlash flank when a joint arrives from the other side (0.001-0.002° half-width,
  ~0.03 mm RSS over the joints at ~1.5 m) and the thermal drift over the minutes in between
  (< 0.005 mm); the terms that do not change (transmission error, bending) are calibrated out.
Each sensor is its own unit (config/sim/world.toml `sensor_truth`): the slow variant calibrates
it first (method sensor), as a station does, which adds the calibrated model's own error (bench:
hole centres 0.015 mm mean, 0.019 mm max, docs/RESULTS.md): ~0.02 mm. Root-sum-square ≈ 0.068 mm
(1σ); the test allows 0.2 mm (about 3σ) at every posture. Measured 0.071-0.153 mm (2026-12-16;
with the nominal file instead: 0.19-0.21 mm). The default-suite variant runs on the world with
the per-unit sensor term switched off (`[sensor_units] enabled = false`: the sensor is its
nominal file, no sensor term), so that it needs no sensor procedure (30 rendered board frames).
"""

from __future__ import annotations

import asyncio
import dataclasses

import numpy as np
import pytest

from sim_devices.operator import SimOperator
from station.assembly import Station
from station.calibration.cell import NEST_SHOTS, CellData
from station.calibration.covariance import skew
from station.calibration.errors import CalibrationError
from station.calibration.method1_procedure import calibrate_method1
from station.calibration.methods import run_calibration
from station.calibration.procedure import Procedure, StepFailed
from station.geometry import transform_points

ROBOT = "r3"
POSTURES = [1, 9, 17]


def cell_data(station: Station, postures: list[int]) -> CellData:
    """The station's calibration cell (its active sensor calibrations) with `postures` as
    ROBOT's only posed postures (a short run: no drift-check posture either)."""
    return dataclasses.replace(
        station.calibration_cell(), postures={ROBOT: postures}, drift_postures={}
    )


@pytest.mark.parametrize(
    "sensor_units",
    [
        pytest.param(False, id="sensor-units-off"),
        pytest.param(
            True,
            id="own-sensor-units-calibrated",
            marks=[pytest.mark.slow, pytest.mark.timeout(1500)],
        ),
    ],
)
def test_method1_recovers_the_true_sensor_pose_of_every_posture(sim_station, sensor_units):
    asyncio.run(asyncio.wait_for(_method1_accuracy(sim_station, sensor_units), 900))


async def _method1_accuracy(sim_station, sensor_units):
    async with sim_station([ROBOT], sensor_units=sensor_units) as (cell, station):
        ins = station.instruments()
        operator = SimOperator(cell)
        if sensor_units:
            sensor = await run_calibration(
                "sensor", Procedure("s", operator), ins, station.cell, [ROBOT]
            )
            station.calibrations.add("sensor", [ROBOT], sensor)
        proc = Procedure("test-m1", operator)
        record = await calibrate_method1(proc, ins, cell_data(station, POSTURES), [ROBOT])
        p_s = np.array([0.0, 0.0, 200.0])  # the feature point: on the optical axis
        errors = []
        for posture in POSTURES:
            await ins.motion[ROBOT].move_to(posture, 30.0)
            H_cal = np.array(record["robots"][ROBOT]["postures"][str(posture)]["H_w_s"])
            H_true = cell.world.H_w_s(ROBOT)
            errors.append(
                np.linalg.norm(transform_points(H_cal, p_s) - transform_points(H_true, p_s))
            )
        print("method1 posture errors at the feature point (mm):", np.round(errors, 4))
        assert max(errors) < 0.2, errors
        assert record["workload"]["tracker"] == (6 + 4 * len(POSTURES)) * NEST_SHOTS
        assert any(p.action["do"] == "place_smr" for p in operator.prompts)
        # the stored covariance (issue 17) at the same point: of the size derived above
        # (≈ 0.06 mm 3D RMS without the robot and the flank terms it does not model)
        block = record["covariance"]["robots"][ROBOT]
        assert record["covariance"]["schema"] == 1
        J = np.hstack([-skew(p_s), np.eye(3)])
        for posture in POSTURES:
            cov = np.array(block["postures"][str(posture)])
            assert np.linalg.eigvalsh(cov).min() > -1e-12
            assert 0.02 < np.sqrt(np.trace(J @ cov @ J.T)) < 0.15


def test_a_beam_break_is_a_redo_and_three_make_the_step_fail(sim_station):
    asyncio.run(asyncio.wait_for(_beam_break(sim_station), 120))


async def _beam_break(sim_station):
    async with sim_station([ROBOT]) as (cell, station):
        cell.tracker.faults.beam_broken = True
        proc = Procedure("test-beam", SimOperator(cell))
        with pytest.raises(StepFailed, match=r"fiducials: failed 3 times, last: .*BEAM"):
            await calibrate_method1(
                proc, station.instruments(), cell_data(station, POSTURES), [ROBOT]
            )
        rejected = [e for e in proc.events if e["kind"] == "rejected"]
        assert len(rejected) == 3


def test_unknown_robot_is_refused_before_any_prompt(offline_station):
    proc = Procedure("x", SimOperator(None))  # type: ignore[arg-type]
    with pytest.raises(CalibrationError, match=r"unknown robot\(s\) \['r9'\]"):
        asyncio.run(calibrate_method1(proc, None, offline_station.cell, ["r9"]))  # type: ignore[arg-type]
    assert proc.events == []
