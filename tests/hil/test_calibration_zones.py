"""Calibrations hold the interference zones: the sensor method's view captures of all four robots
at once (station/calibration/sensor_procedure.py, real motion drivers on the sim robots, the
station's zone plan), then a joint-1 sweep and campaign postures of r3 and of r4 one after the
other as the kinematic methods move them: the sim's own zone watch (sim_devices/zone_watch.py,
the world's true flange points) counts no two neighbours in one zone at once. The same moves
without the zones are counted (the check can fail). The cameras are stand-ins (no rendering):
only the motion is under test."""

from __future__ import annotations

import asyncio
import dataclasses
from types import SimpleNamespace

from sim_devices.operator import SimOperator
from station.calibration.method2_procedure import move_and_read
from station.calibration.procedure import Procedure
from station.calibration.sensor_procedure import _capture_views, _views_of
from tests.hil.conftest import open_sim_station

DEADLINE_S = 600.0  # the one scaled constant: generous for a loaded 2-core machine
ROBOTS = ["r1", "r2", "r3", "r4"]


class Shutter:
    """A camera that answers at once with no image."""

    async def capture(self, timeout_s: float, **_: object) -> SimpleNamespace:
        await asyncio.sleep(0)
        return SimpleNamespace(image=None, sequence=0)


async def _calibration_moves(tmp_path, zones: bool) -> tuple[int, int, list]:
    async with open_sim_station(tmp_path, ROBOTS, sensor_units=False) as (cell, station):
        ins = station.instruments()
        assert ins.zones is not None
        if not zones:
            ins = dataclasses.replace(ins, zones=None)
        ins.cameras = {r: Shutter() for r in ROBOTS}  # type: ignore[misc]
        proc = Procedure("test-zones", SimOperator(cell))
        views = {r: _views_of(station.cell, r) for r in ROBOTS}
        await asyncio.gather(*(_capture_views(proc, ins, r, views[r], 5.0) for r in ROBOTS))
        cp = station.cell.calibration_postures
        assert cp is not None
        for r in ("r3", "r4"):  # as method 2 / 2c move them: one robot after the other
            async with ins.away(r):
                for n in cp.joint1_sweep.numbers() + cp.campaign.numbers()[:40]:
                    await move_and_read(ins, r, n)
        watch = cell.zone_watch
        watch.check(asyncio.get_running_loop().time() + 1e9)
        return watch.violations, watch.stays, watch.log


def test_calibration_moves_keep_neighbours_out_of_each_others_zone(tmp_path):
    violations, stays, log = asyncio.run(
        asyncio.wait_for(_calibration_moves(tmp_path, True), DEADLINE_S)
    )
    assert stays >= 4  # r2 and r4 views, r3 and r4 sweeps/campaigns went into their zones
    assert violations == 0, log


def test_without_the_zones_the_same_moves_are_counted(tmp_path):
    violations, _, _ = asyncio.run(
        asyncio.wait_for(_calibration_moves(tmp_path / "off", False), DEADLINE_S)
    )
    assert violations > 0
