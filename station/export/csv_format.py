"""CSV export: one row per feature per result (RFC 4180: comma, CRLF, header row).

Columns (`CSV_COLUMNS`), all lengths in mm in the car-body frame W:

- `result_id`, `station`, `cycle`, `body_id`, `started`, `finished` (ISO UTC), `verdict`
  (OK | NOK | INCOMPLETE): of the result, repeated on each of its rows;
- `feature_id`, `feature` (name), `kind` (hole | surface), `robot`, `posture`;
- `status` (OK | NOK | NOT_MEASURED), `reason` (why not measured; empty otherwise);
- `measured_{x,y,z}_mm`, `nominal_{x,y,z}_mm`, `deviation_{x,y,z}_mm` (measured − nominal),
  `deviation_normal_mm` (along the outward normal), `diameter_mm` (holes);
- `tolerance_mm`, `normal_tolerance_mm` (± limits; the latter empty when the result has none);
- `calibration_method`, `calibration_id`: the calibration the feature was transformed with;
- `U95_mm`: the expanded uncertainty (95 %; 3D for holes, along the normal for surface points,
  docs/quality.md "Uncertainty"); empty when not measured or from a result without it.

An empty cell is a null (not measured, not applicable); numbers are written in Python's
shortest round-trip form, so a value read back is the value stored.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Mapping
from typing import Any

from station.export.common import (
    ExportError,
    chronological,
    feature_where,
    features,
    field,
    vector,
)

CSV_COLUMNS = (
    "result_id",
    "station",
    "cycle",
    "body_id",
    "started",
    "finished",
    "verdict",
    "feature_id",
    "feature",
    "kind",
    "robot",
    "posture",
    "status",
    "reason",
    "measured_x_mm",
    "measured_y_mm",
    "measured_z_mm",
    "nominal_x_mm",
    "nominal_y_mm",
    "nominal_z_mm",
    "deviation_x_mm",
    "deviation_y_mm",
    "deviation_z_mm",
    "deviation_normal_mm",
    "diameter_mm",
    "tolerance_mm",
    "normal_tolerance_mm",
    "calibration_method",
    "calibration_id",
    "U95_mm",
)

_NUMBER = (int, float)
_OPT_NUMBER = (int, float, type(None))


def to_csv(results: Iterable[Mapping[str, Any]]) -> str:
    """The CSV text (header plus one row per feature per result, oldest result first)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\r\n")
    writer.writerow(CSV_COLUMNS)
    for result in chronological(results):
        head = _result_cells(result)
        for i, feature in enumerate(features(result)):
            writer.writerow(head + _feature_cells(feature, feature_where(result, i)))
    return out.getvalue()


def _result_cells(r: Mapping[str, Any]) -> list[str]:
    where = f"result {r['result_id']}"
    return [
        r["result_id"],
        field(r, "station", str, where),
        _cell(field(r, "cycle", int, where)),
        field(r, "body_id", str, where),
        field(r, "started", str, where),
        r["finished"],
        field(r, "verdict", str, where),
    ]


def _feature_cells(f: Mapping[str, Any], where: str) -> list[str]:
    measured = vector(f, "measured_w_mm", where)
    nominal = vector(f, "nominal_w_mm", where)
    if nominal is None:
        raise ExportError(f"{where}.nominal_w_mm: expected [x, y, z] numbers, got null")
    deviation = vector(f, "deviation_w_mm", where)
    calibration = field(f, "calibration", (dict, type(None)), where) or {}
    normal_tol = f.get("normal_tolerance_mm")
    if normal_tol is not None and not isinstance(normal_tol, _NUMBER):
        raise ExportError(f"{where}.normal_tolerance_mm: expected a number, got {normal_tol!r}")
    return [
        _cell(field(f, "id", int, where)),
        field(f, "name", str, where),
        field(f, "kind", str, where),
        field(f, "robot", str, where),
        _cell(field(f, "posture", int, where)),
        field(f, "status", str, where),
        _cell(field(f, "reason", (str, type(None)), where)),
        *_cells3(measured),
        *_cells3(nominal),
        *_cells3(deviation),
        _cell(field(f, "deviation_normal_mm", _OPT_NUMBER, where)),
        _cell(field(f, "diameter_mm", _OPT_NUMBER, where)),
        _cell(field(f, "tolerance_mm", _NUMBER, where)),
        _cell(normal_tol),
        _cell(calibration.get("method")),
        _cell(calibration.get("id")),
        _cell(field(f, "U95_mm", _OPT_NUMBER, where) if "U95_mm" in f else None),
    ]


def _cells3(v: list[float] | None) -> list[str]:
    return ["", "", ""] if v is None else [_cell(x) for x in v]


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)
