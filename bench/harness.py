"""The simulated station in one process for benchmarks: the daemon's real path minus Zenoh.

Sim devices on their real transports (`SimCell`), drivers built from a station config that
points at the cell's endpoints (`build_drivers`), calibration procedures with an operator that
acts in the world, calibration and result stores, and the daemon's measurement cycle. Only the
comparisons here read the truth (the world); the estimators never do.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from sim_devices.cell import SimCell
from station.calibration.artefact_config import load_artefacts
from station.calibration.instruments import Instruments
from station.calibration.method1_procedure import CellData
from station.calibration.procedure import Procedure, Prompt
from station.calibration.runner import run_calibration
from station.config import load_station_config
from station.daemon.cycle import RobotSetup, finish_body, run_cycle
from station.daemon.devices import build_drivers
from station.daemon.poses import pose_source
from station.features import load_features
from station.geometry import invert, transform_points
from station.store.calibrations import CalibrationStore
from station.store.results import ResultStore
from station.vision.sensor import load_sensor_model

ROOT = Path(__file__).resolve().parents[1]


class WorldOperator:
    """Acts on each prompt in the simulated world (the sim operator, in-process)."""

    def __init__(self, cell: SimCell) -> None:
        self.cell = cell
        self.prompts = 0

    async def show(self, prompt: Prompt) -> None:
        self.prompts += 1
        if prompt.expects == "points":
            asyncio.get_running_loop().create_task(self.cell.act(prompt.action))

    async def wait_ack(self, prompt: Prompt, timeout_s: float) -> dict[str, Any]:
        await self.cell.act(prompt.action)
        return {"by": "bench operator"}


class BenchStation:
    """Start with `async with BenchStation(...) as st:`."""

    def __init__(
        self, time_scale: float = 0.001, bodies: int = 3, world: Path | None = None
    ) -> None:
        self.tmp = Path(tempfile.mkdtemp(prefix="bench-station-"))
        shutil.copytree(ROOT / "config", self.tmp / "config")
        if world is not None:
            shutil.copy(world, self.tmp / "config" / "sim" / "world.toml")
        self.config_path = self.tmp / "config" / "station.toml"
        self.time_scale, self.n_bodies = time_scale, bodies

    async def __aenter__(self) -> BenchStation:
        from sim_devices.cell import vin

        self.config = load_station_config(self.config_path)
        base = self.config_path.parent
        endpoints = base / self.config.devices.endpoints_file
        self.cell = SimCell(
            base / "sim" / "world.toml",
            endpoints.parent / "sim-run",
            self.time_scale,
            [vin(i) for i in range(1, self.n_bodies + 1)],
            # sim and station share one loop here: vision and rendering threads can hold the
            # loop (GIL) past the PLC's usual 1 s station watchdog
            plc_watchdog_s=30.0,
        )
        await self.cell.start()
        endpoints.parent.mkdir(parents=True, exist_ok=True)
        endpoints.write_text(json.dumps(self.cell.endpoints()))
        self.features = load_features(base / self.config.features_file)
        self.sensors = {r.name: load_sensor_model(base / r.sensor_file) for r in self.config.robots}
        self.drivers = build_drivers(self.config, base)
        for device in self.drivers.all():
            await device.connect()
        state = base / self.config.station.state_dir
        self.calibrations = CalibrationStore(state / "calibrations.sqlite")
        self.results = ResultStore(state / "results.sqlite")
        self.cell_data = CellData(
            load_artefacts(base / self.config.artefacts_file),
            self.sensors,
            {
                r.name: [f.posture for f in self.features.for_robot(r.name)]
                for r in self.config.robots
            },
        )
        return self

    async def __aexit__(self, *exc: object) -> None:
        for device in self.drivers.all():
            with contextlib.suppress(Exception):
                await device.close()
        await self.cell.stop()
        self.calibrations.close()
        self.results.close()
        shutil.rmtree(self.tmp, ignore_errors=True)

    def instruments(self) -> Instruments:
        return Instruments(
            tracker=self.drivers.tracker,
            arm=self.drivers.arm,
            cameras={r: d.camera for r, d in self.drivers.robots.items()},
            motion={r: d.motion for r, d in self.drivers.robots.items()},
        )

    async def calibrate(self, method: str, robots: list[str]) -> tuple[dict[str, Any], float]:
        """Run and store (active) a calibration; returns (record, wall seconds)."""
        t0 = time.perf_counter()
        proc = Procedure(f"bench-{method}", WorldOperator(self.cell))
        record = await run_calibration(method, proc, self.instruments(), self.cell_data, robots)
        self.calibrations.add(method, robots, record)
        return record, time.perf_counter() - t0

    def setups(self, robots: list[str] | None = None) -> dict[str, RobotSetup]:
        out = {}
        for r in self.config.robots:
            if robots is not None and r.name not in robots:
                continue
            rec = self.calibrations.active(r.name)
            out[r.name] = RobotSetup(
                self.drivers.robots[r.name],
                self.sensors[r.name],
                None if rec is None else pose_source(r.name, rec.record),
                None if rec is None else {"method": rec.method, "id": rec.id},
            )
        return out

    async def measure(
        self, cycle: int, robots: list[str] | None = None
    ) -> tuple[dict[str, Any], dict[int, dict[str, Any]]]:
        """One cycle; returns (result, truth per feature id captured while the body is in)."""
        truth: dict[int, dict[str, Any]] = {}
        result, body_seq = await run_cycle(
            self.config.station.id,
            cycle,
            self.drivers,
            self.features,
            self.setups(robots),
            self.config.cycle,
            lambda _p: None,
        )
        body = self.cell.world.body
        assert body is not None
        for f in self.features.features:
            truth[f.id] = {"centre_w_mm": body.centres_w_mm[f.id], "normal_w": body.normals_w[f.id]}
        self.results.commit(result["result_id"], result["body_id"], result)
        await finish_body(self.drivers, body_seq, result["verdict"] == "OK", 60.0)
        return result, truth

    async def posture_errors(self, record: dict[str, Any], robot: str) -> dict[int, float]:
        """Per posture: |H_cal(j)·p − H_true(j)·p| at the feature's nominal point p (in S),
        with the robot moved to the posture again (its repeatability included). Truth."""
        out = {}
        for f in self.features.for_robot(robot):
            await self.drivers.robots[robot].motion.move_to(f.posture, 60.0)
            H_true = self.cell.world.H_w_s(robot)
            p_s = transform_points(invert(H_true), f.nominal)
            H_cal = np.array(record["robots"][robot]["postures"][str(f.posture)]["H_w_s"])
            out[f.id] = float(np.linalg.norm(transform_points(H_cal, p_s) - f.nominal))
        return out


def feature_errors(result: dict[str, Any], truth: dict[int, dict[str, Any]]) -> dict[int, float]:
    """Measured vs true, per measured feature (mm): holes the 3D centre error, surface points the
    error along the true normal (their in-plane position is where the stripes cross)."""
    out = {}
    for f in result["features"]:
        if f["measured_w_mm"] is None:
            continue
        d = np.array(f["measured_w_mm"]) - truth[f["id"]]["centre_w_mm"]
        out[f["id"]] = float(
            np.linalg.norm(d) if f["kind"] == "hole" else abs(d @ truth[f["id"]]["normal_w"])
        )
    return out
