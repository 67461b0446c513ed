"""Payloads of the Zenoh API: the enums and one pydantic model per command, reply and
publication (docs/zenoh-api.md). Every JSON payload also carries `"schema": 1` (codec)."""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

SAFE_KEY_CHUNK = r"^[A-Za-z0-9_-]{1,64}$"  # body ids and station ids become key chunks


class State(StrEnum):
    """The sequencer's states (the transitions: station/sequencer/states.py)."""

    IDLE = "idle"
    WAITING_FOR_BODY = "waiting_for_body"
    MEASURING = "measuring"
    CALIBRATING = "calibrating"
    ABORTING = "aborting"
    FAULT = "fault"
    STOPPING = "stopping"


RUNNING_STATES = frozenset(
    {State.WAITING_FOR_BODY, State.MEASURING, State.CALIBRATING, State.ABORTING}
)
"""A cycle or calibration is under way (it ends in idle, fault or stopping)."""


class CalibrationMethod(StrEnum):
    """Method 1 (a pose per posture), 2 (kinematic model) and 2c (with compliance): global
    calibrations; "sensor": each sensor's own camera and laser planes (a local calibration)."""

    POSTURE = "posture"
    KINEMATIC = "kinematic"
    KINEMATIC_COMPENSATED = "kinematic_compensated"
    SENSOR = "sensor"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class _Open(BaseModel):
    """A publication or reply: checked field by field, unknown fields refused."""

    model_config = ConfigDict(extra="forbid")


# --- command payloads ----------------------------------------------------------------------


class Command(_Strict):
    """A command payload (the `schema` field is checked and removed by the codec)."""


class EmptyCommand(Command):
    pass


class MeasureCommand(Command):
    body_id: str | None = Field(default=None, pattern=SAFE_KEY_CHUNK)


class CalibrateCommand(Command):
    method: Annotated[CalibrationMethod, Field(strict=False)]
    robots: list[str] = Field(min_length=1, max_length=64)

    @field_validator("robots")
    @classmethod
    def _distinct(cls, robots: list[str]) -> list[str]:
        twice = sorted({r for r in robots if robots.count(r) > 1})
        if twice:
            raise ValueError(f"robot(s) named more than once: {twice}")
        return robots


class StudyCommand(Command):
    """A gauge study: `runs` cycles of one body, not moved (repeatability) or re-clamped
    between runs (reproducibility); `body_id`: the body the line must present."""

    kind: Literal["repeatability", "reproducibility"]
    runs: int = Field(ge=2, le=1000)
    body_id: str | None = Field(default=None, pattern=SAFE_KEY_CHUNK)


class DriftCheckCommand(Command):
    """A drift check (docs/quality.md "Drift check"): `robots` (none: every robot with a
    reference artefact)."""

    robots: list[str] = Field(default_factory=list, max_length=64)


class AckCommand(Command):
    run_id: str = Field(max_length=200)
    seq: int = Field(ge=1)
    note: str = Field(default="", max_length=2000)


class ActivateCommand(Command):
    robot: str = Field(max_length=64)
    calibration_id: int = Field(ge=1)
    reason: str = Field(min_length=1, max_length=500)


ACCEPTED_IN: dict[str, frozenset[State]] = {
    "measure": frozenset({State.IDLE}),
    "calibrate": frozenset({State.IDLE}),
    "study": frozenset({State.IDLE}),
    "abort": frozenset({State.WAITING_FOR_BODY, State.MEASURING, State.CALIBRATING}),
    "ack": frozenset({State.CALIBRATING}),
    "activate": frozenset({State.IDLE}),
    "reset": frozenset({State.FAULT}),
    "status": frozenset(State),
    "drift-check": frozenset({State.IDLE}),
}
"""The states each command is accepted in (others: refused naming the state)."""

COMMAND_PAYLOADS: dict[str, type[Command]] = {
    "measure": MeasureCommand,
    "calibrate": CalibrateCommand,
    "study": StudyCommand,
    "abort": EmptyCommand,
    "ack": AckCommand,
    "activate": ActivateCommand,
    "reset": EmptyCommand,
    "status": EmptyCommand,
    "drift-check": DriftCheckCommand,
}


# --- publications and the records they carry -----------------------------------------------


class RobotThermalStatement(_Open):
    """Whether the robot's calibration was brought to the cell temperature (docs/quality.md
    "Robot thermal compensation"): the record's and the PLC's cell air temperature (°C; None:
    not known), the links' expansion (1/K) and its source, the link-length factor applied
    (None: not compensated, `reason` says why) and what was not estimated."""

    compensated: bool
    reason: str | None
    calibrated_cell_c: float | None
    cell_c: float | None
    link_expansion_per_c: float | None
    link_expansion_source: str
    link_scale: float | None
    joint_zero_drift: str


class CalibrationRef(_Open):
    """Which calibration measured a feature: the global one (`method`, `id`) and the sensor
    calibration whose model the vision used (`sensor_calibration`; None: the nominal file)."""

    method: CalibrationMethod
    id: int
    sensor_calibration: int | None = None
    thermal: RobotThermalStatement | None = None  # the calibration at the cell temperature


class PostureTiming(_Open):
    """Where a posture's time went, ms: motion and settling, the settled joint read, the
    camera, the vision with the transform into W."""

    move: float
    joints: float
    capture: float
    vision: float
    uncertainty: float | None = None  # U95 of the feature (issue 17)


class FeatureUncertainty(_Open):
    """The terms of a feature's U95 (issue 17; docs/quality.md "Uncertainty"), mm."""

    along: Literal["3D", "normal"]
    u_calibration_robot_mm: float
    u_sensor_mm: float
    lacks: list[str]


class FeatureResult(_Open):
    """One feature of a cycle result; positions and deviations in W, mm."""

    id: int
    name: str
    kind: str
    robot: str
    posture: int
    status: Literal["OK", "NOK", "NOT_MEASURED"]
    reason: str | None
    measured_w_mm: list[float] | None
    nominal_w_mm: list[float]
    deviation_w_mm: list[float] | None
    deviation_normal_mm: float | None
    diameter_mm: float | None
    tolerance_mm: float
    normal_tolerance_mm: float | None
    calibration: CalibrationRef | None
    quality: dict[str, Any] | None
    joints_deg: list[float] | None = None
    timing_ms: PostureTiming | None = None
    # issue 17: expanded uncertainty (95 %), mm: 3D for holes, along the normal for surface
    # points; `uncertainty` its terms and what it lacks (docs/quality.md "Uncertainty")
    U95_mm: float | None = None
    uncertainty: FeatureUncertainty | None = None
    # results at 20 °C (issue 17 item 5): the temperature statement; the point as measured
    # at the body's temperature when measured_w_mm is the compensated one
    temperature: TemperatureStatement | None = None
    measured_at_body_w_mm: list[float] | None = None


class TemperatureStatement(_Open):
    """What a result was measured at and whether it is reported at `reference_c` (°C): the
    PLC's cell air and body temperatures (None: not valid), the body's expansion coefficient
    (1/K) and the fixed point of its growth (W, mm); `reason` says why it was not compensated."""

    cell_c: float | None
    body_c: float | None
    reference_c: float
    compensated: bool
    reason: str | None
    expansion_per_c: float
    fixed_point_w_mm: list[float]


class CycleResult(_Open):
    """`results/<body_id>` and `history/results/...`: the complete result of one body."""

    result_id: str
    station: str
    cycle: int
    body_id: str
    body_seq: int
    started: str
    finished: str
    verdict: Literal["OK", "NOK", "INCOMPLETE"]
    features: list[FeatureResult]
    temperature: TemperatureStatement | None = None  # the body's (issue 17 item 5)


class StatePublication(_Open):
    """`state`: every state change."""

    state: State
    reason: str
    t: str


class FeatureProgress(_Open):
    """`progress` after every feature of a cycle."""

    kind: Literal["feature"]
    cycle: int
    body_id: str
    done: int
    total: int
    feature: FeatureResult


class CalibrationProgress(_Open):
    """`progress` after every step of a calibration (`event`: the procedure's event log)."""

    kind: Literal["calibration"]
    run_id: str
    event: dict[str, Any]


class PromptPublication(_Open):
    """`prompt`: what the operator is asked to do (station.calibration.procedure.Prompt)."""

    run_id: str
    seq: int
    step: str
    text: str
    action: dict[str, Any]
    instrument: str | None
    expects: Literal["ack", "points"]
    points: int | None
    attempt: int
    redo_reason: str | None
    picture: str | None = None  # the step's drawing: station/hmi/static/pictures/<picture>.svg


class CalibrationSummary(_Open):
    """A robot's active calibration (`version`: of that robot in the record)."""

    id: int
    method: CalibrationMethod
    robots: list[str]
    version: int
    created_utc: str
    software_version: str


class CalibrationPublication(_Open):
    """`calibration/<robot>`: stored and activated, or an older one re-activated."""

    robot: str
    calibration: CalibrationSummary | None
    sensor_calibration: CalibrationSummary | None = None


class CalibrationHistoryEntry(_Open):
    """`history/calibration/<robot>/<cal_id>`: the record's summary and that robot's data."""

    id: int
    method: CalibrationMethod
    robots: list[str]
    versions: dict[str, int]
    created_utc: str
    software_version: str
    robot: str
    data: dict[str, Any]


class SpcAlarm(_Open):
    """`alarm/spc/<characteristic>`: a control-chart rule fired at a result's point
    (station/quality/monitor.py, docs/quality.md); values in mm."""

    key: str
    kind: Literal["spc"]
    characteristic: str
    feature_id: int
    chart: str
    rule: int
    rule_text: str
    result_id: str
    body_id: str
    value_mm: float
    centre_mm: float
    lcl_mm: float
    ucl_mm: float
    baseline_n: int


class DriftAlarm(_Open):
    """`alarm/drift/<robot>`: the robot drifted beyond the threshold in `consecutive` checks
    in a row since its calibration's reference: it needs recalibration (mm)."""

    key: str
    kind: Literal["drift"]
    robot: str
    t: str
    drift_mm: float
    threshold_mm: float
    consecutive: int
    calibration: str
    reference_t: str
    text: str


class DriftStatus(_Open):
    """A robot's last drift check in `status.drift` (mm): `kind` reference (the first after its
    calibration, drift 0) or check; `ok` false once `consecutive` checks in a row are beyond
    `threshold_mm` (recalibrate)."""

    t: str
    kind: Literal["reference", "check"]
    trigger: str
    calibration: str
    drift_mm: float
    u_mm: float
    threshold_mm: float
    beyond: bool
    ok: bool
    reference_t: str | None = None


# --- replies (beside `"ok": true`) -----------------------------------------------------------


class MeasureReply(_Open):
    cycle: int


class CalibrateReply(_Open):
    run_id: str


class StudyReply(_Open):
    """The study started; its record follows on `history/studies/<study_id>`."""

    study_id: str
    kind: str
    runs: int


class AbortReply(_Open):
    aborted: State


class AckReply(_Open):
    acked: int


class ActivateReply(_Open):
    robot: str
    calibration: CalibrationSummary | None


class ResetReply(_Open):
    """The fault that `reset` cleared."""

    cleared: str


class StatusReply(_Open):
    station: str
    state: State
    reason: str
    cycle: int | None
    run_id: str | None
    prompt: PromptPublication | None
    devices: dict[str, dict[str, Any]]
    devices_t: str
    calibrations: dict[str, CalibrationSummary | None]
    alarms: list[SpcAlarm] = Field(default_factory=list)  # the newest SPC alarms, oldest first
    sensor_calibrations: dict[str, CalibrationSummary | None] = Field(default_factory=dict)
    warnings: list[str] = Field(default_factory=list)
    # per robot with a reference artefact: its last drift check (None before the first)
    drift: dict[str, DriftStatus | None] = Field(default_factory=dict)


class DriftCheckReply(_Open):
    run_id: str
    robots: list[str]


class ErrorReply(_Open):
    """`"ok": false`: the refusal, naming the field or the state."""

    error: str


REPLIES: dict[str, type[BaseModel]] = {
    "measure": MeasureReply,
    "calibrate": CalibrateReply,
    "study": StudyReply,
    "abort": AbortReply,
    "ack": AckReply,
    "activate": ActivateReply,
    "reset": ResetReply,
    "status": StatusReply,
    "drift-check": DriftCheckReply,
}
