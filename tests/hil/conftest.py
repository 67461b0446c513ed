"""Hardware-in-the-loop fixtures: the simulated cell and the station assembled on it (the real
drivers, built from the shipped station config with the cell's endpoints)."""

from __future__ import annotations

import contextlib
import functools
import shutil
from collections.abc import AsyncIterator, Iterator
from pathlib import Path

import pytest

from sim_devices.cell import SimCell
from station.assembly import Station
from station.tools.launch import switch_off_sensor_units

CONFIG = Path(__file__).resolve().parents[2] / "config"
STATION_TOML = CONFIG / "station.toml"
WORLD = CONFIG / "sim" / "world.toml"
TIME_SCALE = 0.002

_TCP_NOWHERE = {"host": "127.0.0.1", "port": 9}
NOWHERE = {
    "schema": 1,
    "tracker": {"url": "/nonexistent"},
    "arm": {"url": "/nonexistent"},
    "plc": _TCP_NOWHERE,
    "robots": {
        f"r{i}": {
            "motion": _TCP_NOWHERE,
            "camera": _TCP_NOWHERE,
            "joints": {**_TCP_NOWHERE, "interface": "socketcand", "channel": f"can{i - 1}"},
        }
        for i in range(1, 5)
    },
}
"""Endpoints that lead nowhere: a station whose devices are never connected."""


@contextlib.asynccontextmanager
async def open_sim_station(
    tmp_path: Path, robots: list[str], bodies: list[str] | None = None, sensor_units: bool = True
) -> AsyncIterator[tuple[SimCell, Station]]:
    """The sim cell started (its PLC presenting `bodies`, default three VINs), the station
    built on its endpoints (stores in tmp_path), its shared devices and those of `robots`
    connected; everything stopped on exit. `sensor_units` False: the world's per-unit sensor
    truth switched off (every sensor its nominal file; in a copy of config/ in tmp_path)."""
    world = WORLD
    if not sensor_units:
        shutil.copytree(CONFIG, tmp_path / "config")
        world = tmp_path / "config" / "sim" / "world.toml"
        switch_off_sensor_units(world)
    cell = SimCell(world, tmp_path / "run", time_scale=TIME_SCALE, bodies=bodies)
    await cell.start()
    try:
        station = Station.from_config(
            STATION_TOML, endpoints=cell.endpoints(), state_dir=tmp_path / "state"
        )
        try:
            await station.connect(robots)
            yield cell, station
        finally:
            await station.close()
    finally:
        await cell.stop()


@pytest.fixture
def sim_station(tmp_path: Path):
    """`async with sim_station(robots) as (cell, station):` (see `open_sim_station`)."""
    return functools.partial(open_sim_station, tmp_path)


@pytest.fixture
def offline_station(tmp_path: Path) -> Iterator[Station]:
    """The shipped station with no device connected (for checks made before any prompt)."""
    station = Station.from_config(STATION_TOML, endpoints=NOWHERE, state_dir=tmp_path / "state")
    yield station
    station.calibrations.close()
    station.results.close()
