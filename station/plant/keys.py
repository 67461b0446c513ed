"""Every Zenoh key the plant collector uses (docs/zenoh-api.md, docs/plant.md), in one place.

Station keys are `station/<id>/...` from the API contract (`station.api.keys`); plant keys are
`plant/history/...`. Pure string functions: no Zenoh session here.
"""

from __future__ import annotations

import re

from station.api.keys import ROOT, StationKeys
from station.api.models import SAFE_KEY_CHUNK

STATION_ID_PATTERN = re.compile(SAFE_KEY_CHUNK)  # a safe key chunk, as body ids
ANY_STATION = StationKeys("*")

RESULTS_ALL = ANY_STATION.results("**")
CALIBRATION_ALL = ANY_STATION.calibration("**")
ALIVE_ALL = ANY_STATION.alive
PLANT_HISTORY = "plant/history/**"
PLANT_HISTORY_PREFIX = "plant/history/"


def results(station: str, body_id: str) -> str:
    return StationKeys(station).results(body_id)


def calibration(station: str, robot: str) -> str:
    return StationKeys(station).calibration(robot)


def alive(station: str) -> str:
    return StationKeys(station).alive


def history_results(station: str) -> str:
    """Selector for a station's newest results (one reply per result)."""
    return StationKeys(station).history("results")


def history_results_page(station: str, limit: int, before: str | None) -> str:
    """Selector for one page of a station's results, newest first: the `limit` stored before
    result `before` (None: the newest); docs/zenoh-api.md."""
    cursor = "" if before is None else f";before={before}"
    return f"{history_results(station)}?limit={limit}{cursor}"


def history_results_reply(station: str, body_id: str, result_id: str) -> str:
    return StationKeys(station).history("results", f"{body_id}/{result_id}")


def history_calibration(station: str) -> str:
    """Selector for every calibration of a station (one reply per calibration and robot)."""
    return StationKeys(station).history("calibration")


def history_calibration_reply(station: str, robot: str, cal_id: int) -> str:
    return StationKeys(station).history("calibration", f"{robot}/{cal_id}")


def plant_result(station: str, body_id: str, result_id: str) -> str:
    return f"plant/history/results/{station}/{body_id}/{result_id}"


def plant_station(station: str) -> str:
    return f"plant/history/stations/{station}"


def plant_deviation(station: str, feature: str) -> str:
    return f"plant/history/deviations/{station}/{feature}"


def split(key: str) -> list[str]:
    return key.split("/")


def station_of(key: str) -> str | None:
    """The `<id>` of a `station/<id>/...` key, or None for any other key."""
    parts = key.split("/")
    if len(parts) >= 3 and parts[0] == ROOT and STATION_ID_PATTERN.match(parts[1]):
        return parts[1]
    return None
