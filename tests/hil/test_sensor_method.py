"""Method "sensor" on the simulated cell, through the real drivers and sim devices.

The robot carries its sensor through the taught views over the bench board (postures 3001-3015,
config/calibration_postures.toml), the camera driver takes a ring-light and a laser frame at
each; the stored record is checked against the world's truth of that unit
(config/sim/world.toml `sensor_truth`).

Bounds, from bench/bench_sensor_calibration.py at 15 views (docs/RESULTS.md, worst of two
units): focal 0.0063 % (σ from the bundle adjustment 0.0068 %), principal point 0.19 px, plane
angle 0.0030°, plane offset 0.0104 mm (the depth scale of the board poses: σ(fx) · 200 mm ≈
0.014 mm), reprojection 0.024 px. Here the views are reached by the real robot (taught from the
drawings, not the bench's ±0.5 mm / ±0.1° pose error) and the board lies off its drawing by up
to 2.5 mm / 0.35°; the test allows about 3σ of the bench's figures: focal 0.025 %, principal
point 0.6 px, plane angle 0.01°, plane offset 0.04 mm, reprojection 0.1 px (the issue's goal).
Since the detector adds the border corners and divides out the ring light's falloff (same
file, 2026-12-16): bench on 8 world units focal ≤ 0.0065 %, principal point ≤ 0.164 px, offset ≤
0.0101 mm; this test's run 0.0005 %, 0.087 px, 0.0014 / 0.0025 mm: the bounds stand.
"""

from __future__ import annotations

import asyncio
import dataclasses

import numpy as np
import pytest

from sim_devices.operator import SimOperator
from station.calibration.methods import run_calibration
from station.calibration.procedure import Procedure, StepFailed
from station.config.calibration_postures import PostureRange
from station.hmi.pictures import OUT as PICTURES
from station.sensorcal.record import SensorCalibrationRecord, to_sensor_model

ROBOT = "r1"
STATION_TIME_GOAL_S = 300.0  # issue 15: the whole procedure for one sensor ≤ 5 min


@pytest.mark.slow  # 30 rendered board frames: 2-5 min on two loaded cores
@pytest.mark.timeout(1500)
def test_sensor_method_recovers_the_units_truth_and_is_stored_apart(sim_station):
    asyncio.run(asyncio.wait_for(_sensor_method(sim_station), 1500))


async def _sensor_method(sim_station):
    async with sim_station([ROBOT]) as (cell, station):
        world = cell.world
        t0 = world.clock_s
        operator = SimOperator(cell)
        proc = Procedure("test-sensor", operator)
        record = await run_calibration("sensor", proc, station.instruments(), station.cell, [ROBOT])
        assert [p.picture for p in operator.prompts] == [f"mount-{ROBOT}-sensor-board_on_bench"]
        assert all((PICTURES / f"{p.picture}.svg").is_file() for p in operator.prompts)
        station_time_s = world.clock_s - t0
        rec = SensorCalibrationRecord.model_validate(record["robots"][ROBOT]["sensor"])
        got = to_sensor_model(rec, station.sensors[ROBOT])
        truth = world.robot(ROBOT).sensor
        tc, gc = truth.camera, got.camera
        focal_pct = 100 * max(abs(gc.fx_px / tc.fx_px - 1), abs(gc.fy_px / tc.fy_px - 1))
        pp_px = float(np.hypot(gc.cx_px - tc.cx_px, gc.cy_px - tc.cy_px))
        o = np.array(truth.laser_sheet.origin_mm)
        angles, offsets = [], []
        for t, g in zip(truth.lasers, got.lasers, strict=True):
            angles.append(np.degrees(np.arccos(min(1.0, float(np.dot(t.normal, g.normal))))))
            # offset difference at the projector (where both planes pass)
            offsets.append(abs((g.offset_mm - np.dot(g.normal, o)) - (t.offset_mm - t.normal @ o)))
        print(
            f"sensor method {ROBOT}: rms {rec.reprojection_rms_px:.4f} px, focal {focal_pct:.4f} %,"
            f" pp {pp_px:.3f} px, planes {np.round(angles, 4)} deg {np.round(offsets, 4)} mm,"
            f" station time {station_time_s:.0f} s, images {record['workload']['images']}"
        )
        assert rec.reprojection_rms_px <= 0.1
        assert focal_pct <= 0.025
        assert pp_px <= 0.6
        assert max(angles) <= 0.01
        assert max(offsets) <= 0.04
        assert station_time_s <= STATION_TIME_GOAL_S
        # Stored apart: the sensor record is the active sensor calibration, not the global one.
        stored = station.calibrations.add("sensor", [ROBOT], record)
        assert station.calibrations.active_sensor(ROBOT).id == stored.id
        assert station.calibrations.active(ROBOT) is None


def test_too_few_views_fail_at_once_and_nothing_is_stored(sim_station):
    asyncio.run(asyncio.wait_for(_too_few(sim_station), 600))


async def _too_few(sim_station):
    async with sim_station([ROBOT]) as (cell, station):
        postures = station.cell.calibration_postures.model_copy(
            update={"sensor_views": PostureRange(first=3001, count=4)}
        )
        cell_data = dataclasses.replace(station.cell, calibration_postures=postures)
        proc = Procedure("test-sensor-few", SimOperator(cell))
        with pytest.raises(StepFailed, match="too few views: 4"):
            await run_calibration("sensor", proc, station.instruments(), cell_data, [ROBOT])
        assert station.calibrations.active_sensor(ROBOT) is None
        assert not station.calibrations.history(ROBOT)


def test_board_not_found_is_redone_then_fails_naming_the_view(sim_station):
    asyncio.run(asyncio.wait_for(_no_board(sim_station), 900))


async def _no_board(sim_station):
    async with sim_station([ROBOT]) as (cell, station):
        cell.world.board = None  # the board left off the bench: the sensor sees the floor
        postures = station.cell.calibration_postures.model_copy(
            update={"sensor_views": PostureRange(first=3001, count=8)}
        )
        cell_data = dataclasses.replace(station.cell, calibration_postures=postures)
        operator = SimOperator(cell)
        proc = Procedure("test-sensor-board", operator, max_attempts=2)
        with pytest.raises(StepFailed, match=r"failed 2 times.*view v00: board not found"):
            await run_calibration("sensor", proc, station.instruments(), cell_data, [ROBOT])
        rejected = [e for e in proc.events if e["kind"] == "rejected"]
        assert len(rejected) == 2
        assert "board not found" in rejected[0]["reason"]
        assert operator.prompts  # the redos capture again without asking anything
        assert all((PICTURES / f"{p.picture}.svg").is_file() for p in operator.prompts)
        assert station.calibrations.active_sensor(ROBOT) is None
