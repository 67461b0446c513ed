"""Checking what arrives on the bus: result and calibration payloads into plain records.

Pure: a Zenoh key and its payload bytes in; a `ResultRecord` or `CalibrationRecord` out, or
`BadInput` whose message names the key, the field and what is wrong (the collector quarantines
it). The payload shapes are those of docs/zenoh-api.md, `"schema": 1`. Fields the plant does
not use are kept in the stored payload, unchecked, so a station may add fields within schema 1.

A result is checked straight from its bytes (pydantic's JSON validator, which skips the fields
the plant does not read without building them); only a payload that fails there is parsed
again with `json` to name the problem (not JSON, not an object, schema, then the fields).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError

from station.plant.keys import STATION_ID_PATTERN

SCHEMA = 1
MAX_PAYLOAD_BYTES = 4 * 1024 * 1024
SAFE_CHUNK = STATION_ID_PATTERN.pattern


def _iso_time(text: str) -> str:
    try:
        datetime.fromisoformat(text)
    except ValueError:
        raise ValueError(f"not an ISO 8601 time: {text!r}") from None
    return text


IsoTime = Annotated[str, AfterValidator(_iso_time)]


class BadInput(ValueError):
    """A sample the plant cannot store; the message says why."""


class _Lenient(BaseModel):
    model_config = ConfigDict(extra="allow", strict=True)


class _Checked(BaseModel):
    """Only the fields the plant stores; the others stay in the stored text."""

    model_config = ConfigDict(extra="ignore", strict=True)


class CalibrationRef(_Checked):
    method: str
    id: int


class FeatureIn(_Checked):
    id: int
    name: str
    kind: str
    robot: str
    posture: int | None = None
    status: Literal["OK", "NOK", "NOT_MEASURED"]
    reason: str | None = None
    measured_w_mm: list[float] | None = Field(default=None, min_length=3, max_length=3)
    nominal_w_mm: list[float] = Field(min_length=3, max_length=3)
    deviation_w_mm: list[float] | None = Field(default=None, min_length=3, max_length=3)
    deviation_normal_mm: float | None = None
    diameter_mm: float | None = None
    tolerance_mm: float | None = None
    normal_tolerance_mm: float | None = None
    calibration: CalibrationRef | None = None


class ResultIn(_Checked):
    result_id: str = Field(pattern=r"^[A-Za-z0-9_.-]{1,128}$")
    station: str = Field(pattern=SAFE_CHUNK)
    cycle: int = Field(ge=0)
    body_id: str = Field(pattern=SAFE_CHUNK)
    body_seq: int | None = None
    started: IsoTime | None = None
    finished: IsoTime | None = None
    verdict: Literal["OK", "NOK", "INCOMPLETE"]
    features: list[FeatureIn]


class _ResultDoc(ResultIn):
    """A whole result payload of the schema the plant reads (the fast path of `parse_result`)."""

    schema_: int = Field(alias="schema", ge=SCHEMA, le=SCHEMA)  # strict: `true` is refused


class SummaryIn(_Lenient):
    id: int = Field(ge=1)
    method: str
    robots: list[str] = []
    created_utc: IsoTime | None = None
    software_version: str | None = None


class CalibrationIn(_Lenient):
    robot: str = Field(pattern=SAFE_CHUNK)
    calibration: SummaryIn


@dataclass(frozen=True)
class ResultRecord:
    key: str
    result: ResultIn
    text: str  # the payload as it came (stored as it is, without dumping it again)


@dataclass(frozen=True)
class CalibrationRecord:
    key: str
    station: str
    robot: str
    summary: SummaryIn
    payload: dict[str, Any]


def _problems(exc: ValidationError) -> str:
    out = []
    for e in exc.errors()[:5]:
        loc = ".".join(str(p) for p in e["loc"]) or "(payload)"
        out.append(f"payload.{loc}: {e['msg']}")
    more = len(exc.errors()) - 5
    return "; ".join(out) + (f"; and {more} more" if more > 0 else "")


def load_json(key: str, payload: bytes) -> dict[str, Any]:
    """The payload as a JSON object of schema 1, else BadInput."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise BadInput(f"{key}: payload of {len(payload)} bytes is over {MAX_PAYLOAD_BYTES}")
    try:
        data = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise BadInput(f"{key}: payload is not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise BadInput(f"{key}: payload must be a JSON object, got {type(data).__name__}")
    schema = data.get("schema")
    if "schema" not in data:
        raise BadInput(f"{key}: payload.schema: missing (the plant reads schema {SCHEMA})")
    if schema != SCHEMA or isinstance(schema, bool):
        raise BadInput(f"{key}: payload.schema: the plant reads schema {SCHEMA}, got {schema!r}")
    return data


def parse_result(key: str, payload: bytes) -> ResultRecord:
    """A result from `station/<id>/results/<body_id>` or from a history reply
    `station/<id>/history/results/<body_id>/<result_id>`; the key must agree with the payload."""
    parts = key.split("/")
    live = len(parts) == 4 and parts[0] == "station" and parts[2] == "results"
    history = len(parts) == 6 and parts[0] == "station" and parts[2:4] == ["history", "results"]
    if not (live or history):
        raise BadInput(f"{key}: not a result key (station/<id>/results/<body_id>)")
    result, text = _validate_result(key, payload)
    if result.station != parts[1]:
        raise BadInput(f"{key}: payload.station is {result.station!r}, the key says {parts[1]!r}")
    body = parts[3] if live else parts[4]
    if result.body_id != body:
        raise BadInput(f"{key}: payload.body_id is {result.body_id!r}, the key says {body!r}")
    if history and result.result_id != parts[5]:
        said = f"payload.result_id is {result.result_id!r}, the key says {parts[5]!r}"
        raise BadInput(f"{key}: {said}")
    ids = [f.id for f in result.features]
    if len(ids) != len(set(ids)):
        raise BadInput(f"{key}: payload.features: a feature id appears twice")
    return ResultRecord(key, result, text)


def _validate_result(key: str, payload: bytes) -> tuple[ResultIn, str]:
    """The payload's fields the plant stores and its text, else BadInput naming the problem."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise BadInput(f"{key}: payload of {len(payload)} bytes is over {MAX_PAYLOAD_BYTES}")
    try:
        return _ResultDoc.model_validate_json(payload), payload.decode("utf-8")
    except (ValidationError, UnicodeDecodeError):
        pass
    data = load_json(key, payload)  # not JSON, not an object, or not schema 1: said there
    try:
        return ResultIn.model_validate(data), payload.decode("utf-8")
    except ValidationError as exc:
        raise BadInput(f"{key}: {_problems(exc)}") from None


def parse_calibration(key: str, payload: bytes) -> CalibrationRecord:
    """A calibration from `station/<id>/calibration/<robot>` (`{"robot", "calibration":
    summary}`) or from a history reply `station/<id>/history/calibration/<robot>/<cal_id>`
    (the summary with `robot` and `data`)."""
    parts = key.split("/")
    live = len(parts) == 4 and parts[0] == "station" and parts[2] == "calibration"
    history = len(parts) == 6 and parts[0] == "station" and parts[2:4] == ["history", "calibration"]
    if not (live or history):
        raise BadInput(f"{key}: not a calibration key (station/<id>/calibration/<robot>)")
    data = load_json(key, payload)
    shaped = data if live else {"robot": data.get("robot"), "calibration": data}
    try:
        cal = CalibrationIn.model_validate(shaped)
    except ValidationError as exc:
        raise BadInput(f"{key}: {_problems(exc)}") from None
    robot = parts[3] if live else parts[4]
    if cal.robot != robot:
        raise BadInput(f"{key}: payload.robot is {cal.robot!r}, the key says {robot!r}")
    if history and str(cal.calibration.id) != parts[5]:
        raise BadInput(f"{key}: payload.id is {cal.calibration.id}, the key says {parts[5]!r}")
    return CalibrationRecord(key, parts[1], robot, cal.calibration, data)


def parse(key: str, payload: bytes) -> ResultRecord | CalibrationRecord:
    """A result or a calibration, by the key's third (or fourth, for history) chunk."""
    parts = key.split("/") + ["", ""]
    kind = parts[3] if parts[2] == "history" else parts[2]
    if kind == "results":
        return parse_result(key, payload)
    if kind == "calibration":
        return parse_calibration(key, payload)
    raise BadInput(f"{key}: neither a result nor a calibration key")
