"""Q-DAS AQDEF (DFQ) export: description part and K-field values, CRLF lines `Kxxxx[/i] value`.

How a feature becomes characteristics (all deviations in mm, nominal 0, in the body frame W):

- a **hole** gives four: `<name>.X`, `<name>.Y`, `<name>.Z`, the components of the deviation
  vector `deviation_w_mm` (limits ±`tolerance_mm`), and `<name>.N`, the deviation along the
  outward normal `deviation_normal_mm` (limits ±`normal_tolerance_mm`);
- a **surface** point gives one: `<name>.N` (its in-plane position is where the sensor happened
  to sample the sheet, so X/Y/Z deviations of it carry no information about the body).

Why deviations and not coordinates: SPC on a body shop looks for drift of each feature in a
body axis (a fixture or a welding robot that moved), and a deviation with nominal 0 reads the
same on every feature. Why X/Y/Z and not the 3D distance: the distance loses the direction of
the drift; the station's OK/NOK for a hole is |deviation| ≤ tolerance_mm, so a hole inside its
3D tolerance is inside every axis limit (the axis limits are necessary, not sufficient; qs-STAT
sees the 3D verdict only through the axes). A `.N` characteristic gets K2110/K2111 only when
the result carries `normal_tolerance_mm`; no limit is invented.

Values: one block per result (oldest first) with, for every characteristic i, `K0001/i`
(value, 4 decimals = 0.1 µm), `K0002/i` (attribute), `K0004/i` (`DD.MM.YYYY/HH:MM:SS` of the
result's `finished`, UTC) and `K0014/i` (part ident = body id). A NOK value is a valid
measurement (attribute 0; it is outside the limits, which is what SPC is for). A feature that
was NOT_MEASURED has no number: its `K0001/i` line is left out, `K0002/i` is 255 (AQDEF's
"placeholder: value is not shown", the code for a value that does not exist; 129 "invalid"
is for a value that exists but must not be used) and `K0009/i` (value text) holds the reason.

A measured value with an expanded uncertainty (`U95_mm`: 3D for holes, along the normal for
surface points) carries it in its value text: `K0009/i U95_mm=0.0123`.

All results in one file must have the same features (one body type per DFQ file).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from station.export.common import (
    ExportError,
    chronological,
    feature_where,
    features,
    field,
    vector,
)

VALID = 0
PLACEHOLDER = 255  # AQDEF K0002: value not shown (there is no value)

_AXES = {"X": 0, "Y": 1, "Z": 2}


@dataclass(frozen=True)
class Characteristic:
    """One DFQ characteristic: a deviation (mm, nominal 0) of one feature along one quantity."""

    number: str  # K2001
    description: str  # K2002
    feature_id: int
    quantity: str  # "X" | "Y" | "Z" (deviation_w_mm component) | "N" (deviation_normal_mm)
    lower_mm: float | None  # K2110
    upper_mm: float | None  # K2111
    nominal_mm: float = 0.0  # K2101
    unit: str = "mm"  # K2142


def characteristics(result: Mapping[str, Any]) -> list[Characteristic]:
    """The characteristics of a result's features, in feature order."""
    out: list[Characteristic] = []
    for i, f in enumerate(features(result)):
        where = feature_where(result, i)
        fid = field(f, "id", int, where)
        name = field(f, "name", str, where)
        kind = field(f, "kind", str, where)
        if kind == "hole":
            tol = float(field(f, "tolerance_mm", (int, float), where))
            for axis in _AXES:
                out.append(
                    Characteristic(
                        f"{name}.{axis}", f"{name} hole deviation {axis} (W)", fid, axis, -tol, tol
                    )
                )
        elif kind != "surface":
            raise ExportError(f"{where}.kind: expected 'hole' or 'surface', got {kind!r}")
        ntol = f.get("normal_tolerance_mm")
        if ntol is not None and (not isinstance(ntol, int | float) or isinstance(ntol, bool)):
            raise ExportError(f"{where}.normal_tolerance_mm: expected a number, got {ntol!r}")
        lo, hi = (None, None) if ntol is None else (-float(ntol), float(ntol))
        out.append(
            Characteristic(f"{name}.N", f"{name} {kind} deviation along normal", fid, "N", lo, hi)
        )
    return out


def to_dfq(
    results: Iterable[Mapping[str, Any]], part_number: str, part_description: str = ""
) -> str:
    """The DFQ text (CRLF lines) of results of one body type; K1001/K1002 from the arguments."""
    ordered = chronological(results)
    if not ordered:
        raise ExportError("no results to export")
    chars = characteristics(ordered[0])
    for r in ordered[1:]:
        if _signature(r) != _signature(ordered[0]):
            raise ExportError(
                f"result {r['result_id']}: its features differ from those of result "
                f"{ordered[0]['result_id']} (one body type per DFQ file)"
            )
    lines = [f"K0100 {len(chars)}", f"K1001 {_text(part_number)}"]
    if part_description:
        lines.append(f"K1002 {_text(part_description)}")
    for i, c in enumerate(chars, start=1):
        lines += [
            f"K2001/{i} {c.number}",
            f"K2002/{i} {_text(c.description)}",
            f"K2101/{i} {_num(c.nominal_mm)}",
        ]
        if c.lower_mm is not None and c.upper_mm is not None:
            lines += [f"K2110/{i} {_num(c.lower_mm)}", f"K2111/{i} {_num(c.upper_mm)}"]
        lines.append(f"K2142/{i} {c.unit}")
    for r in ordered:
        lines += _values(r, chars)
    return "".join(line + "\r\n" for line in lines)


def _values(result: Mapping[str, Any], chars: list[Characteristic]) -> list[str]:
    rid = result["result_id"]
    when = dfq_time(result["finished"], f"result {rid}.finished")
    body = _text(field(result, "body_id", str, f"result {rid}"))
    by_id = {f["id"]: (i, f) for i, f in enumerate(features(result))}
    lines: list[str] = []
    for n, c in enumerate(chars, start=1):
        index, f = by_id[c.feature_id]
        value, reason = characteristic_value(f, c, feature_where(result, index))
        if value is None:
            lines += [f"K0002/{n} {PLACEHOLDER}", f"K0009/{n} {_text(reason)}"]
        else:
            lines += [f"K0001/{n} {_num(value)}", f"K0002/{n} {VALID}"]
            if isinstance(f.get("U95_mm"), int | float):
                lines.append(f"K0009/{n} U95_mm={_num(float(f['U95_mm']))}")
        lines += [f"K0004/{n} {when}", f"K0014/{n} {body}"]
    return lines


def characteristic_value(
    f: Mapping[str, Any], c: Characteristic, where: str
) -> tuple[float | None, str]:
    """The characteristic's value, or None and the reason it has none."""
    status = field(f, "status", str, where)
    if status == "NOT_MEASURED":
        reason = field(f, "reason", (str, type(None)), where)
        return None, f"not measured: {reason or 'no reason given'}"
    if status not in ("OK", "NOK"):
        raise ExportError(f"{where}.status: expected OK, NOK or NOT_MEASURED, got {status!r}")
    if c.quantity == "N":
        value = field(f, "deviation_normal_mm", (int, float, type(None)), where)
        key = "deviation_normal_mm"
    else:
        dev = vector(f, "deviation_w_mm", where)
        value = None if dev is None else dev[_AXES[c.quantity]]
        key = "deviation_w_mm"
    if value is None:
        raise ExportError(f"{where}.{key}: null although status is {status}")
    return float(value), ""


def dfq_time(iso: str, where: str) -> str:
    """ISO 8601 time (UTC when no offset is given) as AQDEF `DD.MM.YYYY/HH:MM:SS` in UTC."""
    try:
        t = datetime.fromisoformat(iso)
    except ValueError:
        raise ExportError(f"{where}: expected an ISO 8601 time, got {iso!r}") from None
    t = t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)
    return t.strftime("%d.%m.%Y/%H:%M:%S")


def _signature(result: Mapping[str, Any]) -> list[tuple[Any, ...]]:
    return [(c.number, c.feature_id, c.lower_mm, c.upper_mm) for c in characteristics(result)]


def _num(value: float) -> str:
    text = f"{value:.4f}"
    return "0.0000" if text == "-0.0000" else text


def _text(value: str) -> str:
    """A text field on one line (CR/LF would end the K-field)."""
    return " ".join(value.split())
