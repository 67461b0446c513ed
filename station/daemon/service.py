"""`stationd`: one asyncio loop with the drivers, the sequencer, the stores and the Zenoh API.

Start: load and check the config, open the stores, build the drivers (real or simulated by
config only) and connect them (a device that does not answer is retried in the background and
shows in the health report), declare the Zenoh API, then READY. SIGTERM: the running cycle or
calibration is aborted, the devices close, the stores close, STOPPING.

The jobs: `supervisor` (devices, health, outbox, watchdog), `sequencer` (state, the command
table, the run), `runs` (a cycle, a calibration), `history` (the history queryables); this
module builds them, registers the command table's handlers, keeps the `status` snapshot and
answers the commands that are not runs (ack, activate, reset).
"""

from __future__ import annotations

import asyncio
import logging
from collections import deque
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from station.api.keys import StationKeys
from station.api.models import (
    AckCommand,
    AckReply,
    ActivateCommand,
    ActivateReply,
    CalibrateCommand,
    CalibrateReply,
    CalibrationProgress,
    CalibrationPublication,
    CalibrationSummary,
    Command,
    EmptyCommand,
    MeasureCommand,
    MeasureReply,
    PromptPublication,
    ResetReply,
    SpcAlarm,
    State,
    StatePublication,
    StatusReply,
    StudyCommand,
    StudyReply,
)
from station.api.server import StationApi
from station.assembly import RobotSetup, Station
from station.calibration.errors import CalibrationError
from station.calibration.methods import method
from station.clock import utc_now
from station.config import ConfigError, StationConfig
from station.daemon.history import calibration_history, results_history, studies_history
from station.daemon.operator import ZenohOperator
from station.daemon.runs import CalibrationRun, CycleRun
from station.daemon.sequencer import Sequencer
from station.daemon.study import StudyRun
from station.daemon.supervisor import LoopWatchdog, Supervisor
from station.daemon.vision import VisionPool
from station.devices import StationDrivers
from station.quality.alarms import SpcMonitor
from station.quality.studies import StudyStore
from station.sdnotify import Notifier
from station.sequencer.guard import ZonePlanFile, load_zone_plan
from station.store.calibrations import CalibrationStoreError
from station.zenoh_session import open_session

log = logging.getLogger(__name__)


def _log_workers(started: asyncio.Future[list[int]]) -> None:
    if started.cancelled():
        return
    if started.exception() is not None:
        log.error("vision workers failed to start: %s", started.exception())
        return
    log.info("vision workers up (pids %s)", started.result())


def calibration_warnings(
    calibrations: dict[str, CalibrationSummary | None],
    sensors: dict[str, CalibrationSummary | None],
) -> list[str]:
    """What `status` warns about per robot: no sensor calibration (the vision measures with the
    nominal sensor file), or a global calibration made before the active sensor calibration
    (the order is sensor, then global: the global one was measured with another sensor model)."""
    out = []
    for robot, sensor in sensors.items():
        glob = calibrations.get(robot)
        if sensor is None:
            out.append(f"{robot}: no sensor calibration; the vision uses the nominal sensor file")
        elif glob is not None and glob.id < sensor.id:
            out.append(
                f"{robot}: global calibration {glob.id} is older than sensor calibration "
                f"{sensor.id}; calibrate {robot} globally again (order: sensor, then global)"
            )
    return out


class StationDaemon:
    """The daemon (see the module docstring)."""

    def __init__(self, config_path: str | Path, connect: list[str] | None = None) -> None:
        self.config_path = Path(config_path)
        self.connect = connect or []
        self.station = Station.from_config(self.config_path)
        self.config: StationConfig = self.station.config
        self.id = self.station.id
        self.features = self.station.features
        self.calibrations = self.station.calibrations
        self.results = self.station.results
        self.drivers: StationDrivers = self.station.drivers
        self.keys = StationKeys(self.id)
        self.notifier = Notifier()
        self.supervisor = Supervisor(
            self.drivers.all(), self.results, self.keys, self.notifier, self._refresh_status
        )
        self.watchdog = (
            LoopWatchdog(self.notifier, self.notifier.watchdog_s)
            if self.notifier.watchdog_s
            else None
        )
        self.sequencer = Sequencer(self._state_changed)
        self.vision: VisionPool | None = None  # started in start()
        self.zones = self._zone_plan()
        self._setups: tuple[dict[str, int], dict[str, RobotSetup]] | None = None  # by active ids
        self.api: StationApi | None = None
        self.session: Any = None
        self.operator = ZenohOperator(publish=self._publish_prompt)
        self.cycle: int | None = None
        self.run_id: str | None = None
        self._active_calibrations: dict[str, CalibrationSummary | None] = {}
        q = self.config.quality
        self.spc = SpcMonitor(
            self.id, self.results.path.parent, q.baseline_n, q.rules, q.moving_range
        )
        self._alarms: deque[SpcAlarm] = deque(maxlen=q.alarms_kept)
        self.studies = StudyStore(self.results.path.parent / "studies")
        self._active_sensor_calibrations: dict[str, CalibrationSummary | None] = {}
        # The `status` reply, read on Zenoh threads: rebuilt whole on the loop whenever what it
        # shows changes (and with fresh device health every DEVICE_HEALTH_REFRESH_S).
        self._status: StatusReply | None = None
        self._status_payload: dict[str, Any] = {}
        self._refresh_status()
        table = self.sequencer.register
        table("measure", self._measure)
        table("calibrate", self._calibrate)
        table("study", self._study)
        table("abort", lambda _c: self.sequencer.abort())
        table("ack", self._ack)
        table("activate", self._activate)
        table("reset", self._reset)

    def _zone_plan(self) -> ZonePlanFile | None:
        """The config's zone plan, checked against the features' postures (ConfigError)."""
        name = self.config.cycle.zone_plan_file
        if name is None:
            return None
        try:
            plan = load_zone_plan(self.config_path.parent / name)
        except ValueError as exc:
            raise ConfigError([f"cycle.zone_plan_file: {exc}"]) from None
        for robot, steps in plan.steps.items():
            postures = {f.posture for f in self.features.for_robot(robot)}
            if postures != set(steps):
                raise ConfigError(
                    [
                        f"cycle.zone_plan_file: robot {robot} has postures {sorted(postures)} "
                        f"in the features, the plan orders {sorted(steps)}"
                    ]
                )
        return plan

    # --- lifecycle ------------------------------------------------------------------------------

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        # vision on threads, one per core: measured against worker processes (bench_daemon
        # --pool and full runs, docs/RESULTS.md), threads cost less CPU and memory per image for
        # the same loop latency (a process pool loads its workers from here, also after READY)
        self.vision = VisionPool(self.station.sensors, "thread")
        self.vision.start().add_done_callback(_log_workers)
        await self.supervisor.connect_all()
        q = self.config.quality
        stored = self.results.history(limit=2 * q.baseline_n + self.spc.window)
        self.spc.prime(r.payload for r in stored)
        z = self.config.zenoh
        zfile = self.config_path.parent / z.config_file if z.config_file else None
        self.session = open_session(connect=self.connect or z.connect, config_file=zfile)
        self._refresh_active_calibrations()
        self.api = StationApi(
            self.session,
            self.id,
            loop,
            self.handle,
            {
                "results": lambda rest: results_history(self.results, rest),
                "calibration": lambda rest: calibration_history(self.calibrations, rest),
                "studies": lambda rest: studies_history(self.studies, rest),
            },
            self.status_payload,
        )
        self.api.declare()
        self.supervisor.start(self._publish, self.api.linked)
        if self.watchdog is not None:
            self.watchdog.start(loop)
        self._publish_state()
        self.notifier.ready(f"idle, {len(self.config.robots)} robots")
        log.info("stationd %s ready", self.id)

    async def stop(self, reason: str = "SIGTERM") -> None:
        self.notifier.stopping("stopping")
        await self.sequencer.stop()
        if self.sequencer.state is not State.STOPPING:
            self.sequencer.to(State.STOPPING, reason)
        if self.watchdog is not None:
            self.watchdog.stop()
        await self.supervisor.close()
        if self.vision is not None:
            self.vision.close()
        if self.api is not None:
            self.api.close()
        if self.session is not None:
            self.session.close()
        self.calibrations.close()
        self.results.close()

    async def handle(self, name: str, command: Command) -> BaseModel:
        """Run one command through the sequencer's table; refusals are ValueErrors."""
        return await self.sequencer.handle(name, command)

    # --- status and publications ----------------------------------------------------------------

    def status(self) -> StatusReply:
        """The `status` reply, safe on any thread: the snapshot the loop last built, as of the
        last change of state, prompt or calibrations; device health as of `devices_t` (at most
        DEVICE_HEALTH_REFRESH_S old while the loop runs)."""
        assert self._status is not None  # built in __init__
        return self._status

    def status_payload(self) -> dict[str, Any]:
        """`status()` as its JSON fields (dumped once per change, not once per query)."""
        return self._status_payload

    def _refresh_status(self) -> None:
        """Rebuild the `status` reply from the loop's state (one new object, never mutated)."""
        state, reason = self.sequencer.sm.snapshot()
        prompt = self.operator.current
        devices_t, devices = self.supervisor.health
        status = StatusReply(
            station=self.id,
            state=state,
            reason=reason,
            cycle=self.cycle,
            run_id=self.run_id,
            prompt=None if prompt is None else PromptPublication(**prompt.to_dict()),
            devices=devices,
            devices_t=devices_t,
            calibrations=self._active_calibrations,
            alarms=list(self._alarms),
            sensor_calibrations=self._active_sensor_calibrations,
            warnings=calibration_warnings(
                self._active_calibrations, self._active_sensor_calibrations
            ),
        )
        self._status, self._status_payload = status, status.model_dump(mode="json")

    def _refresh_active_calibrations(self) -> None:
        names = [r.name for r in self.config.robots]
        summaries = self.calibrations.active_summaries()
        self._active_calibrations = {
            r: None if r not in summaries else CalibrationSummary(**summaries[r]) for r in names
        }
        sensors = self.calibrations.active_summaries(sensor=True)
        self._active_sensor_calibrations = {
            r: None if r not in sensors else CalibrationSummary(**sensors[r]) for r in names
        }
        self._refresh_status()

    def _publish(self, key: str, payload: BaseModel | dict[str, Any]) -> None:
        if self.api is not None:
            self.api.publish(key, payload)

    def _publish_state(self) -> None:
        state, reason = self.sequencer.sm.snapshot()
        self._publish(self.keys.state, StatePublication(state=state, reason=reason, t=utc_now()))

    def _state_changed(self, state: State, reason: str) -> None:
        self._refresh_status()
        self._publish_state()
        self.notifier.status(f"{state}{': ' + reason if reason else ''}")

    def _publish_prompt(self, prompt: dict[str, Any]) -> None:
        self._refresh_status()
        self._publish(self.keys.prompt, PromptPublication(**prompt))

    # --- commands -------------------------------------------------------------------------------

    def _measure(self, command: MeasureCommand) -> MeasureReply:
        plc = self.drivers.plc
        if not plc.connected:
            raise ValueError(
                f"the line PLC ({plc.name}) is not connected: {plc.health().last_error}"
            )
        self.cycle = cycle = self.results.next_cycle()
        run = CycleRun(
            self.id,
            cycle,
            self.drivers,
            self.features,
            self._robot_setups(),
            self.config.cycle,
            self.results,
            progress=lambda p: self._publish(self.keys.progress, p),
            committed=self._result_committed,
            on_body=lambda b: self.sequencer.to(State.MEASURING, f"cycle {cycle}, body {b}"),
            body_id=command.body_id,
            vision=self.vision,
            zones=self.zones,
        )
        self.sequencer.start(run, State.WAITING_FOR_BODY, f"cycle {cycle}")
        return MeasureReply(cycle=cycle)

    def _result_committed(self, result: dict[str, Any]) -> None:
        """Publish the result (the outbox), then its SPC alarms (kept in the status)."""
        self.supervisor.flush_outbox()
        try:
            alarms = self.spc.update(result)
        except (ValueError, OSError) as exc:  # SPC must never fail a committed cycle
            log.error("SPC of %s failed: %s", result.get("result_id"), exc)
            return
        for payload in alarms:
            alarm = SpcAlarm.model_validate(payload)
            self._alarms.append(alarm)
            self._publish(alarm.key, alarm)
            log.info("SPC alarm %s: rule %d at %s", alarm.characteristic, alarm.rule, alarm.body_id)
        if alarms:
            self._refresh_status()

    def _study(self, command: StudyCommand) -> StudyReply:
        least = self.config.quality.study_min_runs
        if command.runs < least:
            raise ValueError(
                f"runs: {command.runs}, a {command.kind} study needs at least {least} "
                "([quality] study_min_runs)"
            )
        plc = self.drivers.plc
        if not plc.connected:
            raise ValueError(
                f"the line PLC ({plc.name}) is not connected: {plc.health().last_error}"
            )
        self.run_id = study_id = f"study-{utc_now().replace(':', '').replace('.', '')}"
        run = StudyRun(
            study_id,
            command.kind,
            command.runs,
            least,
            self.id,
            self.drivers,
            self.features,
            self._robot_setups(),
            self.config.cycle,
            self.studies,
            on_state=self.sequencer.to,
            progress=lambda p: self._publish(self.keys.progress, p),
            body_id=command.body_id,
        )
        self.sequencer.start(
            run, State.WAITING_FOR_BODY, f"study {study_id} ({command.kind}): run 1/{command.runs}"
        )
        return StudyReply(study_id=study_id, kind=command.kind, runs=command.runs)

    def _robot_setups(self) -> dict[str, RobotSetup]:
        """Per robot: its active calibration if it is of the method its config asks for; built
        again only when the active calibrations changed (decoding the records cost some 0.2 s
        of the loop per cycle)."""
        ids = {robot: s["id"] for robot, s in self.calibrations.active_summaries().items()}
        if self._setups is None or self._setups[0] != ids:
            self._setups = (ids, self.station.robot_setups())
        return self._setups[1]

    def _calibrate(self, command: CalibrateCommand) -> CalibrateReply:
        names = [r.name for r in self.config.robots]
        unknown = [r for r in command.robots if r not in names]
        if unknown:
            raise ValueError(f"robots: unknown robot(s) {unknown} (station has {names})")
        try:
            how = method(command.method)
        except CalibrationError as exc:
            raise ValueError(str(exc)) from None
        self.run_id = run_id = f"cal-{utc_now().replace(':', '').replace('.', '')}"
        run = CalibrationRun(
            run_id,
            how,
            command.robots,
            self.operator,
            self.station.instruments(),
            self.station.calibration_cell(),
            self.calibrations,
            on_event=lambda e: self._publish(
                self.keys.progress, CalibrationProgress(kind="calibration", run_id=run_id, event=e)
            ),
            stored=self._calibration_stored,
        )
        self.sequencer.start(run, State.CALIBRATING, f"{command.method} {','.join(command.robots)}")
        return CalibrateReply(run_id=run_id)

    def _calibration_stored(self, robots: list[str]) -> None:
        self._refresh_active_calibrations()
        for robot in robots:
            self._publish(self.keys.calibration(robot), self._calibration_publication(robot))

    def _calibration_publication(self, robot: str) -> CalibrationPublication:
        return CalibrationPublication(
            robot=robot,
            calibration=self._active_calibrations[robot],
            sensor_calibration=self._active_sensor_calibrations[robot],
        )

    def _ack(self, command: AckCommand) -> AckReply:
        self.operator.ack(command.run_id, command.seq, command.note)
        return AckReply(acked=command.seq)

    def _activate(self, command: ActivateCommand) -> ActivateReply:
        """Make a stored calibration the robot's active one (explicit and logged)."""
        names = [r.name for r in self.config.robots]
        if command.robot not in names:
            raise ValueError(f"robot: unknown robot {command.robot!r} (station has {names})")
        try:
            self.calibrations.activate(command.robot, command.calibration_id, command.reason)
        except CalibrationStoreError as exc:
            raise ValueError(f"calibration_id: {exc}") from None
        self._refresh_active_calibrations()
        publication = self._calibration_publication(command.robot)
        self._publish(self.keys.calibration(command.robot), publication)
        log.info(
            "robot %s: calibration %d activated (%s)",
            command.robot,
            command.calibration_id,
            command.reason,
        )
        sensor = publication.sensor_calibration
        activated = sensor if sensor and sensor.id == command.calibration_id else None
        return ActivateReply(robot=command.robot, calibration=activated or publication.calibration)

    def _reset(self, _command: EmptyCommand) -> ResetReply:
        """Leave FAULT for idle, unless a device the fault was entered for is still gone."""
        gone = self.supervisor.disconnected(self.sequencer.fault_devices)
        if gone:
            errors = {d.name: d.health().last_error for d in self.drivers.all() if d.name in gone}
            detail = "; ".join(f"{name}: {error}" for name, error in errors.items())
            raise ValueError(f"the fault persists: {', '.join(gone)} not connected ({detail})")
        cleared = self.sequencer.sm.reason
        self.sequencer.fault_devices = ()
        self.sequencer.to(State.IDLE, f"reset (was: {cleared})")
        return ResetReply(cleared=cleared)
