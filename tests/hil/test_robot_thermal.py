"""The robot's thermal compensation through the real PLC driver: a kinematic calibration
stamped with the cell temperature the sim PLC's register 30 reports, then a cycle at the end
of the shift (the hall 2 K warmer): every feature says it was compensated, from which to which
temperature, and the cycle measured with the calibration's links grown by the steel's α ΔT."""

from __future__ import annotations

import asyncio
from typing import Any

import numpy as np
import pytest

from station.calibration.method2 import Method2Calibration
from station.calibration.robot_thermal import record_temperature
from station.daemon.cycle import finish_body, run_cycle
from station.features import FeatureList
from station.kinematics import fk_batch
from station.quality.thermal import compensation_of

ROBOT = "r3"
TIMEOUT_S = 240.0  # generous: a loaded machine


class PoseRecorder:
    """Stands in for the U95 (it is handed each H_w_s the cycle measured with)."""

    def __init__(self) -> None:
        self.poses: list[tuple[np.ndarray, np.ndarray]] = []

    def feature(self, _f: Any, H_w_s: np.ndarray, q: np.ndarray, _r: Any) -> dict[str, Any]:
        self.poses.append((np.array(H_w_s), np.array(q)))
        return {}


async def _scenario(sim_station) -> None:
    async with sim_station([ROBOT]) as (cell, station):
        world = cell.world
        t_cal = await station.cell_temperature_c()
        assert t_cal == pytest.approx(world.cell_temperature_c(), abs=0.006)
        truth = world.robot(ROBOT).truth
        # the nominal model at the robot's true base and a nominal hand-eye: a method-2 record
        cal = Method2Calibration(
            ROBOT,
            truth.H_w_b,
            world.robot(ROBOT).H_f_k @ world.robot(ROBOT).H_k_s,
            station.models[ROBOT],
            "nominal",
        )
        record = {
            "method": "kinematic",
            "robots": {ROBOT: {"calibration": cal.to_dict()}},
            "temperature": record_temperature(t_cal, t_cal),
        }
        station.calibrations.add("kinematic", [ROBOT], record)
        world.advance_clock(8 * 3600.0)  # the end of the shift: the hall 2 K warmer
        setup = station.robot_setups([ROBOT], {ROBOT: "kinematic"})[ROBOT]
        recorder = PoseRecorder()
        setup.uncertainty = recorder  # type: ignore[assignment]
        features = FeatureList(
            body_type=station.features.body_type, features=station.features.for_robot(ROBOT)[:3]
        )
        result, seq = await run_cycle(
            station.id,
            1,
            station.drivers,
            features,
            {ROBOT: setup},
            station.config.cycle,
            lambda _p: None,
            compensation=compensation_of(station.config.quality.temperature),
        )
        cell_c = world.cell_temperature_c()
        await finish_body(station.drivers, seq, result["verdict"] == "OK", station.config.cycle)
        assert cell_c - t_cal == pytest.approx(2.0, abs=0.02)
        alpha = 12.0e-6  # config/robots/up50n.toml
        scale = 1.0 + alpha * (cell_c - t_cal)
        for f in result["features"]:
            th = f["calibration"]["thermal"]
            assert th["compensated"] is True, th
            assert th["calibrated_cell_c"] == pytest.approx(t_cal)
            assert th["cell_c"] == pytest.approx(cell_c, abs=0.006)  # 0.01 °C register steps
            assert th["link_scale"] == pytest.approx(scale, abs=1e-7)
        assert len(recorder.poses) == len(features.features)
        model = station.models[ROBOT]
        for H_used, q in recorder.poses:
            H_cold = cal.H_w_s(q)
            p_b_f = fk_batch(model, model.joints_from_controller(q[None]))[0, :3, 3]
            growth = truth.H_w_b[:3, :3] @ ((scale - 1.0) * p_b_f)
            assert np.linalg.norm(growth) > 0.01  # 2 K of steel, the flange 0.7-1.5 m out
            assert np.allclose(H_used[:3, 3] - H_cold[:3, 3], growth, atol=2e-4)
            assert np.allclose(H_used[:3, :3], H_cold[:3, :3], atol=1e-12)


def test_the_cycle_measures_with_the_calibration_at_the_plc_cell_temperature(sim_station):
    asyncio.run(asyncio.wait_for(_scenario(sim_station), TIMEOUT_S))
