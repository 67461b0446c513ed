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

from drivers.errors import DeviceError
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
    DriftAlarm,
    DriftCheckCommand,
    DriftCheckReply,
    DriftStatus,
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
from station.calibration.zones import stranded_text
from station.clock import utc_now
from station.config import ConfigError, StationConfig
from station.daemon.cycle import read_temperatures
from station.daemon.drift import DriftRun
from station.daemon.history import (
    calibration_history,
    page_of,
    results_history,
    studies_history,
)
from station.daemon.operator import ZenohOperator
from station.daemon.runs import CalibrationRun, CycleRun
from station.daemon.sequencer import RunFailed, Sequencer
from station.daemon.study import StudyRun
from station.daemon.supervisor import LatchedFaults, LoopWatchdog, Supervisor
from station.daemon.vision import VisionPool
from station.devices import StationDrivers
from station.quality.alarms import SpcMonitor
from station.quality.drift import DriftSettings
from station.quality.drift_monitor import DriftMonitor
from station.quality.studies import StudyStore
from station.quality.thermal import compensation_of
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
        motions = [r.motion for r in self.drivers.robots.values()]
        self.latched = LatchedFaults(self.drivers.plc, motions, self.sequencer.fault)
        self.supervisor.watch_latched(self.latched, lambda: self.sequencer.state)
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
        # drift checks on the reference artefacts (docs/quality.md): the monitor and schedule
        dq = q.drift
        self.drift = DriftMonitor(
            self.results.path.parent, DriftSettings(dq.threshold_mm, dq.consecutive)
        )
        self._drift_bodies = 0  # results committed since the last scheduled check
        self._drift_last_mono: float | None = None  # when the last check ended (loop time)
        self._drift_pending: set[str] = set()  # robots whose calibration wants a reference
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
        table("drift-check", self._drift_check)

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
        self._drift_last_mono = loop.time()  # the hours of the drift schedule count from here
        self.api = StationApi(
            self.session,
            self.id,
            loop,
            self.handle,
            {
                "results": lambda rest, params: results_history(
                    self.results, rest, page_of(params)
                ),
                "calibration": lambda rest, _: calibration_history(self.calibrations, rest),
                "studies": lambda rest, _: studies_history(self.studies, rest),
            },
            self.status_payload,
        )
        self.api.declare()
        self.supervisor.start(self._publish, self.api.linked)
        if self.station.stranded:  # a calibration the daemon did not finish (zone journal)
            self.sequencer.fault(f"at start: {stranded_text(self.station.stranded)}")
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
            drift=self._drift_status(),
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
        latched = self.latched.check(self.sequencer.state)
        if latched is not None:
            raise ValueError(f"measure refused: {latched}")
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
            compensation=compensation_of(self.config.quality.temperature),
            then=self._drift_if_due,
        )
        self.sequencer.start(run, State.WAITING_FOR_BODY, f"cycle {cycle}")
        return MeasureReply(cycle=cycle)

    def _result_committed(self, result: dict[str, Any]) -> None:
        """Publish the result (the outbox), then its SPC alarms (kept in the status)."""
        self.supervisor.flush_outbox()
        self._drift_bodies += 1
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
        latched = self.latched.check(self.sequencer.state)
        if latched is not None:
            raise ValueError(f"study refused: {latched}")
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
            then=self._drift_if_due,
        )
        self.sequencer.start(run, State.CALIBRATING, f"{command.method} {','.join(command.robots)}")
        return CalibrateReply(run_id=run_id)

    def _calibration_stored(self, robots: list[str]) -> None:
        self._refresh_active_calibrations()
        self._drift_pending.update(robots)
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
        self._drift_pending.add(command.robot)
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

    async def _reset(self, _command: EmptyCommand) -> ResetReply:
        """Leave FAULT for idle (robots in alarm are sent RESET first, then robots a calibration
        left out of park are parked), unless a device the fault was entered for is still gone,
        a device still reports a latched fault or a park move fails."""
        latched = await self.latched.reset()
        if latched is not None:
            raise ValueError(f"the fault persists: {latched}")
        gone = self.supervisor.disconnected(self.sequencer.fault_devices)
        if gone:
            errors = {d.name: d.health().last_error for d in self.drivers.all() if d.name in gone}
            detail = "; ".join(f"{name}: {error}" for name, error in errors.items())
            raise ValueError(f"the fault persists: {', '.join(gone)} not connected ({detail})")
        try:
            await self.station.park_stranded()
        except DeviceError as exc:
            raise ValueError(f"the fault persists: parking {exc.device}: {exc}") from None
        cleared = self.sequencer.sm.reason
        self.sequencer.fault_devices = ()
        self.sequencer.to(State.IDLE, f"reset (was: {cleared})")
        return ResetReply(cleared=cleared)

    # --- drift checks (issue 17: docs/quality.md "Drift check") ---------------------------------

    def _drift_robots(self) -> list[str]:
        return [a.robot for a in self.config.quality.drift.artefacts]

    def _drift_status(self) -> dict[str, DriftStatus | None]:
        out: dict[str, DriftStatus | None] = {}
        for robot in self._drift_robots():
            last = self.drift.last(robot)
            out[robot] = (
                None
                if last is None
                else DriftStatus.model_validate({k: last.get(k) for k in DriftStatus.model_fields})
            )
        return out

    def _drift_check(self, command: DriftCheckCommand) -> DriftCheckReply:
        known = self._drift_robots()
        unknown = [r for r in command.robots if r not in known]
        if unknown:
            raise ValueError(
                f"robots: {unknown} have no reference artefact ([quality.drift] artefacts: {known})"
            )
        if not known:
            raise ValueError("robots: no reference artefact in [quality.drift] artefacts")
        return self._start_drift(command.robots or known, "command")

    def _drift_run(self, robots: list[str], trigger: str) -> DriftRun:
        dq = self.config.quality.drift
        run_id = f"drift-{utc_now().replace(':', '').replace('.', '')}"
        self._drift_pending.difference_update(robots)
        self._drift_bodies = 0
        self._drift_last_mono = asyncio.get_running_loop().time()
        return DriftRun(
            run_id,
            robots,
            self._robot_setups(),
            {a.robot: a for a in dq.artefacts},
            {r: self.features.for_robot(r)[0].posture for r in robots},
            dq.repeats,
            self.config.cycle,
            self.drift,
            trigger,
            self._drift_checked,
            lambda: read_temperatures(self.drivers.plc),
        )

    def _start_drift(self, robots: list[str], trigger: str) -> DriftCheckReply:
        run = self._drift_run(robots, trigger)
        self.run_id = run.run_id
        self.sequencer.start(run, State.MEASURING, f"drift check {run.run_id} ({trigger})")
        return DriftCheckReply(run_id=run.run_id, robots=robots)

    def _drift_checked(self, check: dict[str, Any], alarm: bool) -> None:
        """A robot's check is stored: status, and its alarm when it raises one."""
        self._refresh_status()
        if not alarm:
            return
        robot = check["robot"]
        payload = DriftAlarm(
            key=self.keys.drift_alarm(robot),
            kind="drift",
            robot=robot,
            t=check["t"],
            drift_mm=check["drift_mm"],
            threshold_mm=check["threshold_mm"],
            consecutive=check["consecutive"],
            calibration=check["calibration"],
            reference_t=check["reference_t"],
            text=(
                f"robot {robot} needs recalibration: drift {check['drift_mm']:.3f} mm beyond "
                f"{check['threshold_mm']:g} mm in {check['consecutive']} checks in a row "
                f"since the reference of {check['calibration']} ({check['reference_t']})"
            ),
        )
        self._publish(payload.key, payload)
        log.warning("%s", payload.text)

    async def _drift_if_due(self) -> None:
        """At the end of a cycle or a calibration (still in its state, so a client waiting for
        idle finds the station free): the drift check that is due, if any: a robot's new
        calibration wants its reference, or the schedule ([quality.drift] every_bodies /
        every_h) has come. Its outcome goes to `status.drift` and the log, never into the run's
        idle reason; a check that fails is logged, never failing the run."""
        dq = self.config.quality.drift
        known = self._drift_robots()
        pending = [r for r in known if r in self._drift_pending]
        now = asyncio.get_running_loop().time()
        by_bodies = bool(dq.every_bodies) and self._drift_bodies >= dq.every_bodies
        since = self._drift_last_mono
        by_hours = bool(dq.every_h) and since is not None and now - since >= 3600.0 * dq.every_h
        if pending:
            robots, trigger = pending, "calibration"
        elif known and (by_bodies or by_hours):
            robots, trigger = known, "schedule"
        else:
            return
        try:
            log.info("%s", await self._drift_run(robots, trigger).run())
        except RunFailed as exc:
            log.error("%s", exc)
