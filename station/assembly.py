"""The station, assembled once from its config: what the daemon, the benches and the HIL tests
run on.

`Station.from_config(path)` loads the config and every file it names (features, artefacts,
sensor and robot models, calibration postures), builds the drivers through the registry
(`station.devices`, not yet connected) and the cell data a calibration uses (`cell`), opens the
calibration and result stores, and holds the calibration methods by name. From it come the
per-run pieces: `instruments()` for a calibration, `robot_setups()` for a measurement cycle.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from drivers.errors import DeviceError
from station.calibration.artefact_config import ArtefactConfig, load_artefacts
from station.calibration.cell import MOVE_TIMEOUT_S, CellData
from station.calibration.instruments import Instruments
from station.calibration.methods import (
    METHODS,
    Method,
    PoseSource,
    pose_source,
    run_calibration,
    sensor_model,
)
from station.calibration.procedure import Procedure
from station.calibration.robot_thermal import RobotThermal, robot_thermal
from station.calibration.zones import CalibrationZones
from station.config import ConfigError, StationConfig, load_station_config
from station.config.calibration_postures import CalibrationPostures, load_calibration_postures
from station.devices import RobotDrivers, StationDrivers, build_drivers
from station.features import FeatureList, load_features
from station.kinematics import RobotModel, load_robot_model
from station.kinematics.model_config import load_robot_config
from station.quality.feature_uncertainty import ChainUncertainty
from station.quality.thermal import Temperatures
from station.sensorcal.board import load_board
from station.sequencer.guard import load_zone_plan
from station.store.calibrations import CalibrationStore
from station.store.results import ResultStore
from station.store.zone_journal import ZoneJournal
from station.vision.sensor import SensorModel, load_sensor_model

log = logging.getLogger(__name__)


@dataclass
class RobotSetup:
    """What a robot needs for the cycle: drivers, sensor model, pose source, calibration id."""

    drivers: RobotDrivers
    sensor: SensorModel
    poses: PoseSource | None
    calibration: dict[str, Any] | None
    unusable: str = ""  # why there is no pose source (no or the wrong calibration)
    uncertainty: ChainUncertainty | None = None  # U95 of its features (issue 17)
    thermal: RobotThermal | None = None  # its calibration at the cell temperature

    def at(self, temps: Temperatures) -> RobotSetup:
        """This setup at the PLC's temperatures: the kinematic calibration's links grown to
        the cell temperature when it is compensated; either way `calibration["thermal"]` says
        whether it was and why not (station.calibration.robot_thermal)."""
        if self.thermal is None or self.calibration is None:
            return self
        cal = self.thermal.at(temps.cell_c)
        poses = self.poses
        if cal is not None:

            def poses(_posture: int, q_ctrl_rad: np.ndarray) -> np.ndarray:
                return cal.H_w_s(np.asarray(q_ctrl_rad, dtype=float))

        calibration = {**self.calibration, "thermal": self.thermal.statement(temps.cell_c)}
        return dataclasses.replace(self, poses=poses, calibration=calibration)


@dataclass
class Station:
    """Everything built from one station config (see the module docstring)."""

    config_path: Path
    config: StationConfig
    features: FeatureList
    artefacts: ArtefactConfig
    sensors: dict[str, SensorModel]
    models: dict[str, RobotModel]
    calibration_postures: CalibrationPostures | None
    cell: CellData
    """What a calibration knows of the cell: certificates, sensors, measuring postures (those of
    the features, per robot), robot models, calibration postures."""
    drivers: StationDrivers
    calibrations: CalibrationStore
    results: ResultStore
    methods: Mapping[str, Method]
    """Calibration method name -> the method (`station.calibration.methods`)."""
    repeatability_mm: dict[str, float | None] = field(default_factory=dict)
    """Per robot the ISO 9283 repeatability of its model file (None: not stated)."""
    link_expansion: dict[str, tuple[float | None, str]] = field(default_factory=dict)
    """Per robot its model file's link expansion (1/K, None: not stated) and its source."""
    stranded: dict[str, list[str]] = field(default_factory=dict)
    """Robots a calibration left out of park, holding their shared zones (robot -> zones;
    station.calibration.zones): every later calibration run starts with them held. Read at
    start from `zone_journal`: a daemon killed mid-calibration left those robots unparked."""
    zone_journal: ZoneJournal | None = None

    @classmethod
    def from_config(
        cls,
        path: str | Path,
        *,
        endpoints: dict[str, Any] | None = None,
        state_dir: Path | None = None,
    ) -> Station:
        """Build the station of the config at `path` (ConfigError naming the file and field).

        endpoints: the sim cell's endpoints, used instead of reading `devices.endpoints_file`;
        state_dir: where the stores live instead of the config's `station.state_dir`.
        """
        path = Path(path)
        config = load_station_config(path)
        base = path.parent
        cp_file = config.calibration_postures_file
        drivers = build_drivers(config, base, endpoints)
        features = load_features(base / config.features_file)
        artefacts = load_artefacts(base / config.artefacts_file)
        sensors = {r.name: load_sensor_model(base / r.sensor_file) for r in config.robots}
        models = {r.name: load_robot_model(base / r.model_file) for r in config.robots}
        postures = load_calibration_postures(base / cp_file) if cp_file else None
        board = load_board(base / config.boards_file) if config.boards_file else None
        measuring = {r.name: [f.posture for f in features.for_robot(r.name)] for r in config.robots}
        state = state_dir if state_dir is not None else base / config.station.state_dir
        sections = {r.name: load_robot_config(base / r.model_file).robot for r in config.robots}
        journal = ZoneJournal(state / "zones_held.json")
        return cls(
            config_path=path,
            config=config,
            features=features,
            artefacts=artefacts,
            sensors=sensors,
            models=models,
            calibration_postures=postures,
            cell=CellData(
                artefacts,
                sensors,
                measuring,
                models,
                postures,
                board=board,
                drift_postures={a.robot: a.posture for a in config.quality.drift.artefacts},
            ),
            drivers=drivers,
            zone_journal=journal,
            stranded=journal.load(),
            calibrations=CalibrationStore(state / "calibrations.sqlite"),
            results=ResultStore(state / "results.sqlite"),
            methods=METHODS,
            repeatability_mm={r: c.repeatability_mm for r, c in sections.items()},
            link_expansion={
                r: (c.link_expansion_per_c, c.link_expansion_source) for r, c in sections.items()
            },
        )

    @property
    def id(self) -> str:
        """The station id (Zenoh key chunk `station/<id>`)."""
        return self.config.station.id

    @property
    def robot_names(self) -> list[str]:
        return [r.name for r in self.config.robots]

    def calibration_zones(self) -> CalibrationZones | None:
        """A fresh zone interlock for a calibration run: the zone plan's zones (`[cycle]
        zone_plan_file`), parking at the calibration posture; none without either."""
        name, cp = self.config.cycle.zone_plan_file, self.calibration_postures
        if name is None or cp is None:
            return None
        try:
            plan = load_zone_plan(self.config_path.parent / name)
        except ValueError as exc:
            raise ConfigError([f"cycle.zone_plan_file: {exc}"]) from None
        return CalibrationZones(
            plan.zones,
            cp.calibration_posture,
            MOVE_TIMEOUT_S,
            stranded=self.stranded,
            journal=None if self.zone_journal is None else self.zone_journal.save,
        )

    async def park_stranded(self) -> None:
        """Park every robot a calibration left out of park, one after the other (each holds
        its own zones, so no two stand in one), and give its zones back (DeviceError from the
        move: that robot and the ones after it stay listed)."""
        zones = self.calibration_zones()
        if zones is None:
            self.stranded.clear()
            return
        for robot in sorted(self.stranded):
            async with zones.away(robot, self.drivers.robots[robot].motion):
                pass

    def instruments(self) -> Instruments:
        """The drivers a calibration uses, by role; fresh workload counters and zone
        interlock for each run."""
        robots = self.drivers.robots
        return Instruments(
            tracker=self.drivers.tracker,
            arm=self.drivers.arm,
            cameras={r: d.camera for r, d in robots.items()},
            motion={r: d.motion for r, d in robots.items()},
            joints={r: d.joints for r, d in robots.items()},
            outage_window_s=self.config.cycle.outage_ride_through_s,
            cell_temperature=self.cell_temperature_c,
            zones=self.calibration_zones(),
        )

    async def cell_temperature_c(self) -> float | None:
        """The PLC's cell air temperature now (°C); None when not valid or the PLC does not
        answer (logged)."""
        try:
            return (await self.drivers.plc.read_temperatures()).cell_c
        except DeviceError as exc:
            log.warning("no cell temperature from the PLC: %s", exc)
            return None

    async def calibrate(
        self, method: str, proc: Procedure, robots: list[str], cell: CellData | None = None
    ) -> dict[str, Any]:
        """Run the guided procedure of `method` for `robots` (CalibrationError for an unknown
        method); the complete record, not stored. `cell`: instead of `self.cell` (benches that
        shorten a campaign)."""
        return await run_calibration(
            method,
            proc,
            self.instruments(),
            self.calibration_cell() if cell is None else cell,
            robots,
        )

    def active_sensor(self, robot: str) -> tuple[SensorModel, int | None]:
        """Robot `robot`'s sensor model and the id of the sensor calibration it comes from:
        its active sensor calibration, or the nominal file (None) before there is one."""
        record = self.calibrations.active_sensor(robot)
        if record is None:
            return self.sensors[robot], None
        return sensor_model(robot, record.record, self.sensors[robot]), record.id

    def calibration_cell(self) -> CellData:
        """The cell for a calibration: each robot's sensor as its active sensor calibration
        says (the global calibrations measure with it), else the nominal file."""
        sensors = {r: self.active_sensor(r)[0] for r in self.sensors}
        return dataclasses.replace(self.cell, sensors=sensors)

    def robot_setups(
        self, robots: list[str] | None = None, methods: Mapping[str, str] | None = None
    ) -> dict[str, RobotSetup]:
        """Per robot (default: every robot): its active calibration if it is of the method the
        robot measures with (`methods[robot]`, default its configured `calibration_method`);
        otherwise the setup says why it is unusable."""
        setups = {}
        for robot in self.config.robots:
            if robots is not None and robot.name not in robots:
                continue
            wanted = (methods or {}).get(robot.name, robot.calibration_method)
            record = self.calibrations.active(robot.name)
            sensor, sensor_id = self.active_sensor(robot.name)
            setup = RobotSetup(self.drivers.robots[robot.name], sensor, None, None)
            if record is None:
                setup.unusable = f"robot {robot.name} has no active calibration"
            elif record.method != wanted:
                setup.unusable = (
                    f"robot {robot.name}: its active calibration {record.id} is method "
                    f"{record.method}, the station config asks for {wanted}"
                )
            else:
                setup.poses = pose_source(robot.name, record.record)
                setup.calibration = {
                    "method": record.method,
                    "id": record.id,
                    "sensor_calibration": sensor_id,
                }
                setup.uncertainty = ChainUncertainty(
                    robot.name, record.record, self.repeatability_mm.get(robot.name)
                )
                alpha, source = self.link_expansion.get(robot.name, (None, ""))
                setup.thermal = robot_thermal(
                    robot.name,
                    record.record,
                    self.config.quality.temperature.compensate_robots,
                    alpha,
                    source,
                )
            setups[robot.name] = setup
        return setups

    async def connect(self, robots: list[str] | None = None) -> None:
        """Connect the shared devices and those of `robots` (default: all); the first failure
        raises (the daemon instead connects each device itself and retries in the background)."""
        for device in self.drivers.all(robots):
            await device.connect()

    async def close(self) -> None:
        """Close every device (errors ignored: it is going away) and the stores."""
        for device in self.drivers.all():
            with contextlib.suppress(DeviceError, OSError):
                await device.close()
        self.calibrations.close()
        self.results.close()
