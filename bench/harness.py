"""The simulated station in one process for benchmarks: the daemon's real path minus Zenoh.

Sim devices on their real transports (`SimCell`), the station assembled from its config with
the cell's endpoints (`Station.from_config`, as the daemon builds it), calibration procedures
with the in-process sim operator (`SimOperator`), and the daemon's measurement cycle. Only the
comparisons here read the truth (the world); the estimators never do.
"""

from __future__ import annotations

import asyncio
import dataclasses
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim_devices.cell import SimCell
from sim_devices.operator import SimOperator
from sim_devices.world import World
from station.assembly import RobotSetup, Station
from station.calibration.cell import CellData
from station.calibration.procedure import Procedure
from station.config import StationConfig
from station.daemon.cycle import finish_body, measure_robot, run_cycle
from station.devices import StationDrivers
from station.features import FeatureList
from station.geometry import invert, transform_points
from station.sequencer.guard import ZoneGuard, load_zone_plan
from station.store.calibrations import CalibrationStore
from station.store.results import ResultStore

ROOT = Path(__file__).resolve().parents[1]


@dataclass
class Capture:
    """One body image as the world rendered it: the feature in view, the true sensor pose in W."""

    robot: str
    feature_id: int | None
    H_w_s: np.ndarray


class CaptureLog:
    """Records every body image the sim cameras render (wraps `World.render` on the instance:
    the cameras call it by attribute at each capture). Truth, for the benches' scoring only."""

    def __init__(self, world: World) -> None:
        self.world = world
        self.items: list[Capture] = []
        self._render = world.render
        world.render = self._recording_render  # type: ignore[method-assign]

    def _recording_render(self, name: str, exposure_us: float | None = None) -> np.ndarray:
        w = self.world
        if w.body is not None and w.sensor_on_bench != name and w.target_at != ("stand", name):
            f = w.feature_in_view(name)
            self.items.append(Capture(name, None if f is None else f.id, w.H_w_s(name)))
        return self._render(name, exposure_us)

    def last(self, robot: str, feature_id: int) -> Capture | None:
        """The latest capture of `robot` with `feature_id` in view (None if there is none)."""
        for c in reversed(self.items):
            if c.robot == robot and c.feature_id == feature_id:
                return c
        return None

    def clear(self) -> None:
        self.items.clear()


class BenchStation:
    """Start with `async with BenchStation(...) as st:`."""

    def __init__(
        self,
        time_scale: float = 0.001,
        bodies: int = 3,
        world: Path | None = None,
        vins: list[str] | None = None,
    ) -> None:
        """vins: the body ids the PLC presents in order (default: `bodies` distinct VINs); the
        same VIN again is the same body (its deviations), relocated in the fixture."""
        self.vins = vins
        self.captures: CaptureLog | None = None
        self.tmp = Path(tempfile.mkdtemp(prefix="bench-station-"))
        shutil.copytree(ROOT / "config", self.tmp / "config")
        if world is not None:
            shutil.copy(world, self.tmp / "config" / "sim" / "world.toml")
        self.config_path = self.tmp / "config" / "station.toml"
        self.time_scale, self.n_bodies = time_scale, bodies
        self.methods: dict[str, str] = {}  # robot -> the method it measures with

    async def __aenter__(self) -> BenchStation:
        from sim_devices.cell import vin

        self.cell = SimCell(
            self.config_path.parent / "sim" / "world.toml",
            self.tmp / "sim-run",
            self.time_scale,
            self.vins or [vin(i) for i in range(1, self.n_bodies + 1)],
            # sim and station share one loop here: vision and rendering threads can hold the
            # loop (GIL) past the PLC's usual 1 s station watchdog
            plc_watchdog_s=30.0,
        )
        await self.cell.start()
        self.station = Station.from_config(self.config_path, endpoints=self.cell.endpoints())
        await self.station.connect()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.station.close()
        await self.cell.stop()
        shutil.rmtree(self.tmp, ignore_errors=True)

    @property
    def config(self) -> StationConfig:
        return self.station.config

    def guard(self) -> ZoneGuard | None:
        """A fresh guard of the station's zone plan (`[cycle] zone_plan_file`), so that the
        bench's robots share the cell's zones as the daemon's cycle does (the sim counts any
        two robots in one zone at once)."""
        name = self.config.cycle.zone_plan_file
        return None if name is None else load_zone_plan(self.config_path.parent / name).guard()

    @property
    def features(self) -> FeatureList:
        return self.station.features

    @property
    def drivers(self) -> StationDrivers:
        return self.station.drivers

    @property
    def calibrations(self) -> CalibrationStore:
        return self.station.calibrations

    @property
    def results(self) -> ResultStore:
        return self.station.results

    async def calibrate(
        self, method: str, robots: list[str], cell: CellData | None = None
    ) -> tuple[dict[str, Any], float]:
        """Run and store (active) a calibration; from now on `robots` measure with `method`.
        Returns (record, wall seconds). cell: instead of the station's (a shortened campaign).

        A global method first calibrates the sensor of each of `robots` that has none (method
        sensor: a station is commissioned sensor first, then globally), unless the world's
        sensor is exactly its nominal file (the sensor-units switch off, the ideal world):
        nothing to calibrate there. The seconds returned are the global method's only."""
        if method != "sensor":
            uncalibrated = [
                r
                for r in robots
                if self.station.active_sensor(r)[1] is None
                and self.cell.world.robot(r).sensor != self.station.sensors[r]
            ]
            if uncalibrated:
                await self.calibrate("sensor", uncalibrated)
            if cell is not None:  # the shortened campaign measures with the sensor calibrations
                cell = dataclasses.replace(cell, sensors=self.station.calibration_cell().sensors)
        t0 = time.perf_counter()
        proc = Procedure(f"bench-{method}", SimOperator(self.cell))
        record = await self.station.calibrate(method, proc, robots, cell)
        self.calibrations.add(method, robots, record)
        if method != "sensor":
            self.methods.update(dict.fromkeys(robots, method))
        return record, time.perf_counter() - t0

    def setups(self, robots: list[str] | None = None) -> dict[str, RobotSetup]:
        """The cycle's robot setups: each robot's active calibration if it is of the method the
        bench last calibrated it with (else its configured one)."""
        return self.station.robot_setups(robots, self.methods)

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
            guard=self.guard(),
        )
        body = self.cell.world.body
        assert body is not None
        for f in self.features.features:
            truth[f.id] = {"centre_w_mm": body.centres_w_mm[f.id], "normal_w": body.normals_w[f.id]}
        self.results.commit(result["result_id"], result["body_id"], result)
        await finish_body(self.drivers, body_seq, result["verdict"] == "OK", self.config.cycle)
        return result, truth

    def record_captures(self) -> CaptureLog:
        """Start recording the true sensor pose of every body image (see `CaptureLog`)."""
        if self.captures is None:
            self.captures = CaptureLog(self.cell.world)
        return self.captures

    def body_truth(self) -> dict[int, dict[str, Any]]:
        """Truth per feature id of the body now clamped (the CMM of paper tables 4-5)."""
        body = self.cell.world.body
        assert body is not None, "no body in the fixture"
        return {
            f.id: {"centre_w_mm": body.centres_w_mm[f.id], "normal_w": body.normals_w[f.id]}
            for f in self.features.features
        }

    async def measure_clamped(
        self,
        cycle: int,
        repeats: int,
        feature_ids: list[int] | None = None,  # None: every feature
        robots: list[str] | None = None,
        first_feature_ids: list[int] | None = None,
    ) -> tuple[list[dict[str, Any]], dict[int, dict[str, Any]]]:
        """One body, `repeats` measurements while it stays clamped (no relocation).

        The first is the daemon's cycle (PLC handshake, result stored) over `first_feature_ids`
        (default: `feature_ids`); the others re-run the cycle's per-robot
        measurement on the clamped body over `feature_ids`; then the body is released. Returns
        (the results in order, the body's truth per feature id). While captures are recorded
        (`record_captures`), each measured feature also carries `truth_fed_w_mm` (see
        `truth_fed_w_mm`: the same image and robot stop, the vision replaced by the truth).
        """

        def subset(ids: list[int] | None) -> FeatureList:
            if ids is None:
                return self.features
            return FeatureList(
                body_type=self.features.body_type,
                features=[self.features.by_id[i] for i in ids],
            )

        def annotate(result: dict[str, Any]) -> None:
            if self.captures is not None:
                for f in result["features"]:
                    p = self.truth_fed_w_mm(f, truth)
                    f["truth_fed_w_mm"] = None if p is None else p.tolist()
                self.captures.clear()

        setups = self.setups(robots)
        first = subset(first_feature_ids if first_feature_ids is not None else feature_ids)
        if self.captures is not None:
            self.captures.clear()
        result, body_seq = await run_cycle(
            self.config.station.id,
            cycle,
            self.drivers,
            first,
            setups,
            self.config.cycle,
            lambda _p: None,
            guard=self.guard(),
        )
        truth = self.body_truth()
        self.results.commit(result["result_id"], result["body_id"], result)
        annotate(result)
        results = [result]
        again = subset(feature_ids)
        for _ in range(repeats - 1):
            guard = self.guard()
            runs = await asyncio.gather(
                *(
                    measure_robot(
                        setup,
                        again.for_robot(name),
                        self.config.cycle,
                        lambda _r: None,
                        None,
                        guard,
                    )
                    for name, setup in setups.items()
                )
            )
            results.append(
                {"body_id": result["body_id"], "features": [f for run in runs for f in run]}
            )
            annotate(results[-1])
        await finish_body(self.drivers, body_seq, result["verdict"] == "OK", self.config.cycle)
        return results, truth

    def truth_fed_w_mm(
        self, feature: dict[str, Any], truth: dict[int, dict[str, Any]]
    ) -> np.ndarray | None:
        """The feature as the station would report it had its vision returned the true feature
        centre in S: true centre in W → S with the true sensor pose of the image (the robot's
        repeatability included) → W with the active calibration's pose for the posture and
        joints read. None when the feature was not measured or its image was not recorded."""
        if self.captures is None or feature.get("joints_deg") is None:
            return None
        cap = self.captures.last(feature["robot"], feature["id"])
        if cap is None:
            return None
        p_s = transform_points(invert(cap.H_w_s), truth[feature["id"]]["centre_w_mm"])
        poses = self.setups([feature["robot"]])[feature["robot"]].poses
        assert poses is not None
        H_w_s = poses(feature["posture"], np.radians(feature["joints_deg"]))
        return transform_points(H_w_s, p_s)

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
