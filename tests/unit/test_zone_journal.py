"""The zone journal (station/store/zone_journal.py): what calibration runs hold, on disk, so a
restarted daemon knows which robots may stand in a zone."""

from __future__ import annotations

import asyncio
import json

import pytest

from station.assembly import Station
from station.calibration.zones import CalibrationZones
from station.store.zone_journal import ZoneJournal
from tests.offline_daemon import offline_daemon_in


def test_holdings_round_trip_and_no_holding_removes_the_file(tmp_path):
    journal = ZoneJournal(tmp_path / "zones_held.json")
    assert journal.load() == {}
    journal.save({"r2": ["left_middle"], "r3": []})
    assert journal.load() == {"r2": ["left_middle"]}
    journal.save({})
    assert not journal.path.exists()


@pytest.mark.parametrize(
    ("text", "match"),
    [("{not json", "zone journal .*zones_held.json"), ('{"schema": 2, "held": {}}', "schema 1")],
)
def test_a_bad_journal_is_an_error_naming_the_file(tmp_path, text, match):
    path = tmp_path / "zones_held.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        ZoneJournal(path).load()


class Motion:
    def __init__(self, name: str) -> None:
        self.name = name

    async def move_to(self, posture: int, timeout_s: float) -> None:
        await asyncio.sleep(0)


def test_a_run_writes_what_it_holds_and_empties_it_once_parked(tmp_path):
    journal = ZoneJournal(tmp_path / "zones_held.json")
    zones = CalibrationZones({"left_middle": ("r1", "r2")}, 1000, 5.0, journal=journal.save)
    during: list[dict[str, list[str]]] = []

    async def run() -> None:
        async with zones.away("r1", Motion("r1")):  # type: ignore[arg-type]
            during.append(journal.load())

    asyncio.run(run())
    assert during == [{"r1": ["left_middle"]}]
    assert journal.load() == {}


def test_a_restarted_station_reads_the_robots_a_killed_run_left_in_a_zone(tmp_path):
    first = offline_daemon_in(tmp_path)
    path = first.station.zone_journal.path
    path.write_text(json.dumps({"schema": 1, "held": {"r2": ["left_middle"]}}))
    station = Station.from_config(first.config_path, state_dir=path.parent)
    assert station.stranded == {"r2": ["left_middle"]}
