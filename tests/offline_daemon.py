"""A daemon built in process on a config whose devices lead nowhere (unit and HIL tests)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from station.daemon.service import StationDaemon

CONFIG = Path(__file__).resolve().parents[1] / "config"


def offline_daemon_in(
    tmp_path: Path,
    connect: list[str] | None = None,
    plc_port: int | None = None,
    r1_motion_port: int | None = None,
) -> StationDaemon:
    """A daemon on a copy of the station config whose endpoints lead nowhere (never connected),
    but for the line PLC and r1's motion when their ports (on 127.0.0.1) are given."""
    shutil.copytree(CONFIG, tmp_path / "config")
    tcp = {"host": "127.0.0.1", "port": 9}
    robots = {
        f"r{i}": {
            "motion": tcp,
            "camera": tcp,
            "joints": {"interface": "socketcand", **tcp, "channel": f"can{i - 1}"},
        }
        for i in range(1, 5)
    }
    endpoints = {"schema": 1, "tracker": {"url": "/nonexistent"}, "arm": {"url": "/nonexistent"}}
    plc = tcp if plc_port is None else {"host": "127.0.0.1", "port": plc_port}
    if r1_motion_port is not None:
        robots["r1"]["motion"] = {"host": "127.0.0.1", "port": r1_motion_port}
    endpoints |= {"plc": plc, "robots": robots}
    (tmp_path / "var" / "sim1").mkdir(parents=True)
    (tmp_path / "var" / "sim1" / "endpoints.json").write_text(json.dumps(endpoints))
    return StationDaemon(tmp_path / "config" / "station.toml", connect)
