"""Results at 20 °C through the real PLC driver: the cycle reads the sim PLC's temperature
block (the world's cell air and body temperature) once the body is clamped, and every feature
states it and is brought to 20 °C about the configured fixed point."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from station.assembly import RobotSetup
from station.daemon.cycle import finish_body, run_cycle
from station.features import FeatureList
from station.quality.thermal import compensation_of

ROBOT = "r1"
TIMEOUT_S = 240.0  # generous: a loaded machine


async def _scenario(sim_station) -> None:
    async with sim_station([ROBOT]) as (cell, station):
        world = cell.world
        world.advance_clock(8 * 3600.0)  # the end of the shift: the hall at 22 °C
        features = FeatureList(
            body_type=station.features.body_type, features=station.features.for_robot(ROBOT)[:3]
        )
        setup = RobotSetup(
            station.drivers.robots[ROBOT],
            station.sensors[ROBOT],
            lambda _posture, _q: world.H_w_s(ROBOT),  # the truth: no calibration error
            {"method": "truth", "id": 0},
        )
        comp = compensation_of(station.config.quality.temperature)
        result, seq = await run_cycle(
            station.id,
            1,
            station.drivers,
            features,
            {ROBOT: setup},
            station.config.cycle,
            lambda _p: None,
            compensation=comp,
        )
        body_c = world.body_temperature_c()
        await finish_body(station.drivers, seq, result["verdict"] == "OK", station.config.cycle)
        assert body_c == pytest.approx(22.0, abs=0.05)
        t = result["temperature"]
        assert t["compensated"] is True
        assert t["body_c"] == pytest.approx(body_c, abs=0.01)
        assert t["cell_c"] == pytest.approx(body_c, abs=0.01)
        measured = [f for f in result["features"] if f["measured_w_mm"] is not None]
        assert measured, result["features"]
        for f in result["features"]:
            assert f["temperature"]["body_c"] == t["body_c"]
        for f in measured:
            assert f["temperature"]["compensated"] is True
            back = comp.to_reference(np.array(f["measured_at_body_w_mm"]), t["body_c"])
            assert np.allclose(f["measured_w_mm"], back)
            shrink = np.linalg.norm(np.subtract(f["measured_at_body_w_mm"], f["measured_w_mm"]))
            # 2 K of steel at the feature's distance from the locating pin (the W origin)
            dist = np.linalg.norm(f["measured_at_body_w_mm"])
            assert shrink == pytest.approx(dist * 11.5e-6 * 2.0, rel=0.02)


def test_results_state_the_plc_temperatures_and_are_at_20c(sim_station):
    asyncio.run(asyncio.wait_for(_scenario(sim_station), TIMEOUT_S))
