"""Station configuration: TOML files read with tomllib, validated with pydantic.

Every error names the file, the dotted path of the field and what was expected, e.g.
`config/station.toml: robots[2].model_file: expected a string, got 3`. Units live in field names
(`_mm`, `_deg`, `_s`). Relative paths in a file are relative to that file's folder.

Here: the station config (`StationConfig`, `config/station.toml`) and the shared model helpers;
`station.config.calibration_postures`: the calibration postures file of methods 2 and 2c. Which
driver a device entry may name is the driver registry's business (`station.devices`).
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic_core import ErrorDetails

from station.geometry import from_rpy

M = TypeVar("M", bound=BaseModel)

_EXPECTED = {
    "float_type": "a number",
    "float_parsing": "a number",
    "int_type": "an integer",
    "int_parsing": "an integer",
    "int_from_float": "an integer",
    "string_type": "a string",
    "bool_type": "true or false",
    "bool_parsing": "true or false",
    "list_type": "a list",
    "dict_type": "a table",
    "model_type": "a table",
    "finite_number": "a finite number",
}


def _unit_vector(n: tuple[float, float, float]) -> tuple[float, float, float]:
    norm = float(np.linalg.norm(n))
    if not np.isfinite(norm) or abs(norm - 1.0) > 1e-3:
        raise ValueError(f"expected a unit vector, got length {norm:.6g}")
    return (float(n[0]) / norm, float(n[1]) / norm, float(n[2]) / norm)


UnitVector = Annotated[tuple[float, float, float], AfterValidator(_unit_vector)]
"""A direction in a config file: must have length 1 (±0.1 %), stored normalised."""


class ConfigError(ValueError):
    """A config file that cannot be used; `errors` holds one line per problem."""

    def __init__(self, errors: list[str]) -> None:
        super().__init__("\n".join(errors))
        self.errors = errors


class StrictModel(BaseModel):
    """Base of every config model: unknown fields are errors, values are not coerced silently."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def dotted_path(loc: tuple[int | str, ...]) -> str:
    """('robots', 2, 'dh', 3, 'alpha_deg') -> 'robots[2].dh[3].alpha_deg'."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out or "(top level)"


def describe_error(error: ErrorDetails) -> str:
    """What one pydantic error says, in the project's words ("expected a number, got ...")."""
    kind = error["type"]
    got = error.get("input")
    if kind == "missing":
        return "missing required field"
    if kind == "extra_forbidden":
        return "unknown field"
    if kind in _EXPECTED:
        return f"expected {_EXPECTED[kind]}, got {json.dumps(got, default=str)}"
    if kind == "literal_error":
        return f"expected one of {error['ctx']['expected']}, got {json.dumps(got, default=str)}"
    message = str(error["msg"]).removeprefix("Value error, ")
    if isinstance(got, dict | list):  # a whole table or list: the message says what is wrong
        return message
    return f"{message}, got {json.dumps(got, default=str)}"


def format_validation_error(source: str, exc: ValidationError) -> list[str]:
    """One line `SOURCE: path: problem` per pydantic error."""
    return [f"{source}: {dotted_path(e['loc'])}: {describe_error(e)}" for e in exc.errors()]


def read_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file; a missing file or a syntax error becomes a ConfigError naming the file."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError([f"{path}: file not found"]) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([f"{path}: TOML syntax error: {exc}"]) from None
    except UnicodeDecodeError as exc:
        raise ConfigError([f"{path}: not UTF-8 text (byte {exc.start}: {exc.reason})"]) from None
    except RecursionError:
        raise ConfigError([f"{path}: TOML nested too deeply"]) from None
    except OSError as exc:
        raise ConfigError([f"{path}: cannot read: {exc.strerror or exc}"]) from None


def validate(source: str, data: dict[str, Any], model: type[M]) -> M:
    """Validate parsed data against `model`, errors prefixed by `source`.

    Strictly: a number written as a string ("600") or a boolean where a number belongs is an
    error, not converted; an integer is a number. (JSON mode, so that TOML arrays are accepted
    for tuples, which pydantic's strict Python mode refuses.)"""
    try:
        text = json.dumps(data, default=str)
    except ValueError as exc:
        raise ConfigError([f"{source}: {exc}"]) from None
    except RecursionError:
        raise ConfigError([f"{source}: nested too deeply"]) from None
    try:
        return model.model_validate_json(text, strict=True)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(source, exc)) from None


def load_toml_model(path: str | Path, model: type[M]) -> M:
    """Read a TOML file and validate it against `model`."""
    path = Path(path)
    return validate(str(path), read_toml(path), model)


class StationSection(StrictModel):
    """Identity of the station and where it keeps its state."""

    id: str = Field(pattern=r"^[A-Za-z0-9_-]{1,32}$", description="Zenoh key chunk station/<id>")
    description: str = ""
    state_dir: str = Field(description="folder of the SQLite stores, relative to the config file")


class DeviceEntry(StrictModel):
    """One device: `driver` names its driver in the registry (`station.devices.DRIVERS`, e.g.
    "netcam"); where it is: `endpoint` names an entry of the sim endpoints file (dotted, e.g.
    "robots.r1.motion"), or the transport fields the driver needs are given directly (a real
    device).

    Serial devices: `url` (a tty such as /dev/laser-tracker, or socket://host:port). TCP devices
    (Modbus, network camera): `host`, `port`. CAN: `interface` (socketcan, pcan, kvaser,
    socketcand, virtual), `channel`, and for socketcand `host`/`port`. OpenCV camera: `source`
    (device index, file, or GStreamer/URL string).
    """

    driver: str
    endpoint: str | None = None
    url: str | None = None
    host: str | None = None
    port: int | None = Field(default=None, ge=1, le=65535)
    interface: str | None = None
    channel: str | None = None
    source: str | None = None
    timeout_s: float = Field(default=2.0, gt=0)


class RobotDevices(StrictModel):
    """A robot's devices: motion (Modbus TCP), joint readout (CAN), sensor camera."""

    motion: DeviceEntry
    joints: DeviceEntry
    camera: DeviceEntry
    counts_per_deg: tuple[float, float, float, float, float, float] = (1000.0,) * 6


class RobotEntry(StrictModel):
    """One robot of the cell: its kinematic model and its sensor, as files next to this config."""

    name: str = Field(pattern=r"^[A-Za-z0-9_-]{1,32}$")
    model_file: str
    sensor_file: str
    calibration_method: Literal["posture", "kinematic", "kinematic_compensated"] = "posture"
    devices: RobotDevices | None = None


class StationDevices(StrictModel):
    """The cell's shared devices; `endpoints_file` (relative to this config) is read when an
    entry names an `endpoint` (the simulated cell writes it, see `station-sim`)."""

    endpoints_file: str | None = None
    tracker: DeviceEntry
    arm: DeviceEntry
    plc: DeviceEntry


class ZenohSection(StrictModel):
    """The daemon's Zenoh session: a config file (relative to this file) and/or endpoints."""

    config_file: str | None = None
    connect: list[str] = Field(default_factory=list)


class CycleSection(StrictModel):
    """Measurement cycle timing and fault handling (s)."""

    body_timeout_s: float = Field(default=600.0, gt=0)
    move_timeout_s: float = Field(default=60.0, gt=0)
    settle_s: float = Field(default=0.0, ge=0)
    joints_max_age_s: float = Field(default=0.1, gt=0)
    capture_timeout_s: float = Field(default=5.0, gt=0)
    retries: int = Field(default=2, ge=0, le=10)
    # the zone interlock between neighbouring robots and each robot's posture order
    # (station/sequencer/guard.py; relative to this file); none: no zones, program order
    zone_plan_file: str | None = None

    # a posture or PLC step that meets a lost link waits this long for the reconnect before it
    # counts an attempt (counted from when the outage was first met)
    outage_ride_through_s: float = Field(default=10.0, ge=0)
    # the body must have left the station this long after the result was reported
    release_timeout_s: float = Field(default=60.0, gt=0)


class MotionSection(StrictModel):
    """How the station plays the robots' taught postures (station/approach.py)."""

    # every move to posture N goes via its approach posture N + 30000 first, so each joint
    # arrives moving the same way (backlash on one flank); false: programs without approaches
    approach_postures: bool = True


class TemperatureSection(StrictModel):
    """Results at the reference temperature (ISO 1, docs/quality.md "Results at 20 °C"): the
    body's expansion coefficient (1/K; steel 11.5e-6) and the point the fixture holds it by
    (body frame W, mm: the primary locating pin), about which it grows."""

    compensate: bool = True
    reference_c: float = 20.0
    expansion_per_c: float = Field(default=11.5e-6, ge=0, lt=1e-3)
    fixed_point_w_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)


class DriftArtefact(StrictModel):
    """One robot's drift-check artefact: its hole (drawing position in W, normal, diameter) and
    the robot program posture that looks at it."""

    robot: str
    posture: int = Field(ge=1, le=65535)
    centre_w_mm: tuple[float, float, float]
    normal: tuple[float, float, float]
    diameter_mm: float = Field(gt=0)


class DriftSection(StrictModel):
    """Drift checks on the reference artefacts (docs/quality.md "Drift check"): `repeats`
    approaches per check, the alarm after `consecutive` checks beyond `threshold_mm`; on a
    schedule every `every_bodies` results and/or every `every_h` hours (0: not on that count)."""

    threshold_mm: float = Field(default=0.06, gt=0)
    consecutive: int = Field(default=2, ge=1, le=100)
    repeats: int = Field(default=3, ge=1, le=50)
    every_bodies: int = Field(default=0, ge=0)
    every_h: float = Field(default=0.0, ge=0)
    artefacts: list[DriftArtefact] = Field(default_factory=list)

    @field_validator("artefacts")
    @classmethod
    def _one_per_robot(cls, artefacts: list[DriftArtefact]) -> list[DriftArtefact]:
        names = [a.robot for a in artefacts]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"one drift artefact per robot, repeated: {', '.join(dupes)}")
        return artefacts


class QualitySection(StrictModel):
    """SPC alarms after every committed result (docs/quality.md, "Alarms from the daemon").

    `baseline_n` results since the last calibration give each characteristic's frozen I-MR
    limits; `rules` are the Nelson rules published as alarms. The defaults (docs/RESULTS.md "Quality
    reports and SPC"): rules 1 (one point beyond 3σ) and 2 (9 on one side), 0.0026 + 0.0037
    false alarms per point at known limits, detecting a 1.5σ shift within 9 points with 0.46
    and 0.58 (rules 3, 4, 7 detect 0.002-0.04 of it for similar rates), on a 100-point
    baseline (estimated limits: the any-rule rate is 0.063 from 20 points, 0.030 from 100,
    0.025 at known limits).
    """

    baseline_n: int = Field(default=100, ge=20, le=10_000)
    rules: list[int] = Field(default_factory=lambda: [1, 2], min_length=1)
    moving_range: bool = Field(
        default=False,
        description="also publish rule 1 of the moving-range chart (0.0092 per point in control)",
    )
    alarms_kept: int = Field(default=20, ge=1, le=1000)
    study_min_runs: int = Field(
        default=25,
        ge=2,
        le=1000,
        description="fewest runs of a gauge study (type-1 floor 25, station/quality/gauge.py)",
    )
    temperature: TemperatureSection = TemperatureSection()
    drift: DriftSection = DriftSection()

    @field_validator("rules")
    @classmethod
    def _nelson(cls, rules: list[int]) -> list[int]:
        bad = [r for r in rules if r not in range(1, 9)]
        if bad or len(set(rules)) != len(rules):
            raise ValueError(f"expected distinct Nelson rules 1-8, got {rules}")
        return sorted(rules)


class StationConfig(StrictModel):
    """Top level of `config/station.toml`."""

    schema_version: Literal[1] = 1
    station: StationSection
    robots: list[RobotEntry] = Field(min_length=1)
    features_file: str
    artefacts_file: str
    devices: StationDevices | None = None
    calibration_postures_file: str | None = None
    boards_file: str | None = None
    zenoh: ZenohSection = ZenohSection()
    cycle: CycleSection = CycleSection()
    motion: MotionSection = MotionSection()
    quality: QualitySection = QualitySection()

    @field_validator("robots")
    @classmethod
    def _unique_robot_names(cls, robots: list[RobotEntry]) -> list[RobotEntry]:
        names = [r.name for r in robots]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"robot names must be unique, repeated: {', '.join(dupes)}")
        return robots

    @model_validator(mode="after")
    def _drift_artefacts_of_known_robots(self) -> StationConfig:
        names = {r.name for r in self.robots}
        unknown = [a.robot for a in self.quality.drift.artefacts if a.robot not in names]
        if unknown:
            raise ValueError(f"quality.drift.artefacts: unknown robot(s) {unknown}")
        return self


def load_station_config(path: str | Path) -> StationConfig:
    """Load and validate a station config and check that the files it names exist."""
    path = Path(path)
    config = load_toml_model(path, StationConfig)
    base = path.parent
    missing = []
    for i, robot in enumerate(config.robots):
        for field in ("model_file", "sensor_file"):
            ref = getattr(robot, field)
            if not (base / ref).is_file():
                missing.append(f"{path}: robots[{i}].{field}: file not found: {base / ref}")
    optional = {
        "calibration_postures_file": config.calibration_postures_file,
        "boards_file": config.boards_file,
        "zenoh.config_file": config.zenoh.config_file,
    }
    named = {"features_file": config.features_file, "artefacts_file": config.artefacts_file}
    for field, ref_name in {**named, **optional}.items():
        if ref_name is None:
            continue
        ref = base / ref_name
        if not ref.is_file():
            missing.append(f"{path}: {field}: file not found: {ref}")
    if missing:
        raise ConfigError(missing)
    return config


class PoseConfig(StrictModel):
    """A rigid transform in a config file: translation `xyz_mm` and `rpy_deg` = (roll, pitch, yaw)
    with R = Rz(yaw)·Ry(pitch)·Rx(roll) (see station.geometry.se3)."""

    xyz_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def H(self) -> np.ndarray:
        """The 4×4 transform."""
        r, p, y = (float(np.radians(a)) for a in self.rpy_deg)
        return from_rpy(r, p, y, self.xyz_mm)
