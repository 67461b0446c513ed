"""The simulated cell in one process: the world and every sim device on real transports.

`SimCell` starts the tracker and the arm on pty pairs (symlinked under `run_dir`, so paths stay
valid across restarts), the sensor cameras on loopback TCP, one socketcand server for the robots'
CAN buses, a Modbus TCP server per robot controller and one for the line PLC. `endpoints()` is
what the daemon's sim config reads. `act(action)` carries out an operator prompt's action in the
world (the sim operator). `zone_watch` counts the times two neighbouring robots were in one of
their shared zones at once (sim_devices/zone_watch.py, zones of motion.toml beside the world
file). Everything is seeded by the world file.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim_devices import camera_render, sim_arm, sim_tracker
from sim_devices.sim_camera import SimCamera, SimCameraConfig, bind_render
from sim_devices.sim_plc import BodyEvent, SimLinePlc, SimPlcConfig
from sim_devices.sim_robot import MotionEvent, SimRobotConfig, SimRobotController, socketcand_sink
from sim_devices.socketcand_server import SocketcandServer
from sim_devices.world import BeamBlocked, World
from sim_devices.zone_watch import ZoneWatch, load_zones
from station.config import ConfigError, read_toml

log = logging.getLogger(__name__)
PROBE_NAME = "BALL6"


def vin(n: int) -> str:
    """The n-th body id of the simulated line: a valid 17-character VIN."""
    return f"WSM{n:014d}"


@dataclass
class _TrackerSource:
    """What the sim tracker measures: the world's SMR (beam blocked when there is none)."""

    world: World

    def measure_smr(self) -> np.ndarray:
        try:
            return self.world.tracker_measure()[0]
        except BeamBlocked as exc:
            raise sim_tracker.BeamBlocked(str(exc)) from None


@dataclass
class _ArmSource:
    """Probe points on the artefact the sim operator is probing."""

    world: World
    artefact: tuple[str, ...]

    def next_points(self, n: int, probe_radius_mm: float) -> np.ndarray:
        return self.world.probe(self.artefact, n)[0]


def load_programs(path: Path) -> dict[str, dict[int, list[float]]]:
    """Robot programs (controller joints in deg per posture number) by robot: the measuring
    postures, the calibration postures (sweeps, campaign), the drift-check postures and their
    approach postures (station/approach.py) alike."""
    data = read_toml(path)
    out: dict[str, dict[int, list[float]]] = {}
    for table in ("postures", "calibration_postures", "reference_postures", "approach_postures"):
        rows = data.get(table, [])
        if not isinstance(rows, list):
            raise ConfigError([f"{path}: {table}: expected a list of tables"])
        for i, row in enumerate(rows):
            try:
                joints = [float(v) for v in row["joints_deg"]]
                if len(joints) != 6:
                    raise ValueError(f"joints_deg has {len(joints)} values, expected 6")
                out.setdefault(str(row["robot"]), {})[int(row["posture"])] = joints
            except KeyError as exc:
                raise ConfigError([f"{path}: {table}[{i}].{exc.args[0]}: missing"]) from None
            except (TypeError, ValueError) as exc:
                raise ConfigError([f"{path}: {table}[{i}]: {exc}"]) from None
    return out


def free_or_any(port: int | None) -> int:
    """`port` if nothing listens on it on 127.0.0.1, else 0 (the OS picks one)."""
    if not port:
        return 0
    with socket.socket() as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            return 0
    return port


def previous_ports(endpoints: dict[str, Any] | None) -> dict[str, int]:
    """TCP ports of an earlier run's endpoints file by device (`plc`, `can`, `r1.motion`, ...);
    whatever is missing or malformed is left out."""
    out: dict[str, int] = {}
    if not isinstance(endpoints, dict):
        return out

    def take(name: str, entry: Any) -> None:
        if isinstance(entry, dict) and isinstance(entry.get("port"), int):
            out[name] = entry["port"]

    take("plc", endpoints.get("plc"))
    robots = endpoints.get("robots")
    for robot, devices in (robots if isinstance(robots, dict) else {}).items():
        if isinstance(devices, dict):
            take(f"{robot}.motion", devices.get("motion"))
            take(f"{robot}.camera", devices.get("camera"))
            take("can", devices.get("joints"))
    return out


class SimCell:
    """The simulated cell (see the module docstring). `ports` (device -> TCP port, see
    `previous_ports`) asks for the ports of an earlier run, so that a daemon still running
    finds the devices again after a restart of the sim, as it would find real ones."""

    def __init__(
        self,
        world_file: str | Path,
        run_dir: str | Path,
        time_scale: float = 1.0,
        bodies: list[str] | None = None,
        plc_watchdog_s: float = 1.0,
        ports: dict[str, int] | None = None,
    ) -> None:
        self.world_file = Path(world_file)
        self.ports = ports or {}
        self.world = World.from_file(self.world_file)
        self.run_dir = Path(run_dir)
        self.time_scale = time_scale
        self.plc_watchdog_s = plc_watchdog_s
        self.bodies = bodies if bodies is not None else [vin(i) for i in range(1, 4)]
        self.programs = load_programs(self.world_file.parent / "programs.toml")
        # the cell's own check of the zones between neighbours (motion.toml beside the world)
        motion_file = self.world_file.parent / "motion.toml"
        zones = load_zones(motion_file) if motion_file.exists() else []
        self.zone_watch = ZoneWatch(zones, self.world.flange_points_w_mm)
        self.tracker: sim_tracker.SimTracker | None = None
        self.arm: sim_arm.SimArm | None = None
        self.cameras: dict[str, SimCamera] = {}
        self.robots: dict[str, SimRobotController] = {}
        self.plc: SimLinePlc | None = None
        self.can: SocketcandServer | None = None
        self._ports: list[Any] = []
        self.serial_ports: dict[str, Any] = {}  # "tracker"/"arm" -> its SimSerialPort (unplug)

    async def start(self) -> None:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        w, scale = self.world, self.time_scale
        self.tracker, port = await sim_tracker.serve(
            _TrackerSource(w),
            sim_tracker.SimTrackerConfig(
                time_scale=scale, measure_time_s=w.config.tracker.measure_time_s
            ),
            link_path=str(self.run_dir / "tracker"),
            stated_std_mm=w.tracker_sigma_mm,
        )
        self._ports.append(port)
        self.serial_ports["tracker"] = port
        self.tracker_url = port.url
        radius = w.config.arm.probe_radius_mm
        self.arm, port = await sim_arm.serve(
            None,
            sim_arm.SimArmConfig(probes={PROBE_NAME: radius}, probe=PROBE_NAME, time_scale=scale),
            link_path=str(self.run_dir / "arm"),
        )
        self._ports.append(port)
        self.serial_ports["arm"] = port
        self.arm_url = port.url
        names = list(w.robots)
        self.can = SocketcandServer(
            channels=tuple(f"can{i}" for i in range(len(names))),
            port=free_or_any(self.ports.get("can")),
        )
        await self.can.start()
        for i, name in enumerate(names):
            rc = w.robot(name).config
            q0 = list(rc.calibration_joints_deg)
            controller = SimRobotController(
                SimRobotConfig(
                    postures_deg=self.programs.get(name, {}),
                    initial_deg=q0,
                    time_scale=scale,
                    repeatability_deg=rc.encoder_sigma_deg,
                    seed=w.config.seed + i,
                    name=f"sim_robot_{name}",
                ),
                can_sink=socketcand_sink(self.can, f"can{i}"),
                on_motion=lambda event, name=name: self._on_motion(name, event),
                modbus_port=free_or_any(self.ports.get(f"{name}.motion")),
            )
            await controller.start()
            self.robots[name] = controller
            self.zone_watch.stands(name, np.asarray(q0), time.monotonic())
            w.robot_at(name, np.radians(q0))
            sensor = w.robot(name).sensor
            await asyncio.to_thread(camera_render.prepare, sensor)
            camera = SimCamera(
                bind_render(w.render, name),
                SimCameraConfig(exposure_us=int(sensor.exposure.exposure_us), time_scale=scale),
                port=free_or_any(self.ports.get(f"{name}.camera")),
            )
            await camera.start()
            self.cameras[name] = camera
        self.plc = SimLinePlc(
            SimPlcConfig(
                bodies=self.bodies, time_scale=scale, station_watchdog_s=self.plc_watchdog_s
            ),
            on_body=self._on_body,
            port=free_or_any(self.ports.get("plc")),
            # the PLC's cell-air and body sensors read the world's temperatures (their own
            # error is not modelled)
            temperatures=lambda: (w.cell_temperature_c(), w.body_temperature_c()),
        )
        await self.plc.start()
        log.info("sim cell started: %s", self.endpoints())

    async def stop(self) -> None:
        for camera in self.cameras.values():
            await camera.stop()
        for controller in self.robots.values():
            await controller.stop()
        if self.plc is not None:
            await self.plc.stop()
        if self.can is not None:
            await self.can.stop()
        for port in self._ports:
            await port.stop()

    def _on_motion(self, name: str, event: MotionEvent) -> None:
        if event.kind == "start":
            m = self.robots[name].logic
            self.zone_watch.moved(name, m.q_from_deg, m.q_to_deg, m.t_start, m.t_move_end)
        elif event.kind == "stopped":
            self.zone_watch.stands(name, np.degrees(event.q_rad), event.t_mono_s)
        if event.kind in ("arrived", "stopped"):
            self.world.robot_at(name, event.q_rad)

    def _on_body(self, event: BodyEvent) -> None:
        if event.kind == "loaded":
            self.world.load_body(event.body_id)
        elif event.kind == "released":
            self.world.unload_body()

    def endpoints(self) -> dict[str, Any]:
        """Where each device is served (what the daemon's sim config reads)."""
        assert self.can is not None
        assert self.plc is not None
        return {
            "schema": 1,
            "tracker": {"url": self.tracker_url},
            "arm": {"url": self.arm_url},
            "plc": {"host": "127.0.0.1", "port": self.plc.port},
            "robots": {
                name: {
                    "motion": {"host": "127.0.0.1", "port": ctrl.modbus_port},
                    "joints": {
                        "interface": "socketcand",
                        "host": "127.0.0.1",
                        "port": self.can.port,
                        "channel": f"can{i}",
                    },
                    "camera": {"host": "127.0.0.1", "port": self.cameras[name].port},
                }
                for i, (name, ctrl) in enumerate(self.robots.items())
            },
        }

    async def act(self, action: dict[str, Any]) -> None:
        """Carry out an operator prompt's action in the world (the sim operator's hands)."""
        w, do = self.world, action.get("do")
        if do == "place_smr":
            w.place_smr(*action["location"])
        elif do == "move_arm":
            w.move_arm(action["robot"])
        elif do == "sensor_to_bench":
            w.put_sensor_on_bench(action["robot"])
        elif do == "target_to_bench":
            w.put_target_on_bench()
        elif do == "target_on_stand":
            w.put_target_on_stand(action["robot"])
        elif do == "mount":
            w.mount(action["robot"], action["tool"])
        elif do == "probe":
            assert self.arm is not None
            await self.arm.probe(
                int(action["points"]), _ArmSource(w, tuple(str(a) for a in action["artefact"]))
            )
        else:
            raise ValueError(f"sim operator: unknown action {action!r}")
