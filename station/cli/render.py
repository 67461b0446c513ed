"""Plain-text views for `stationctl`: progress bar, results table, status, listings.

Pure functions from the payloads of docs/zenoh-api.md to text (no colour, no terminal library).
Lengths are mm in the car-body frame W.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

from station.api.models import State

BAR_WIDTH = 30


def progress_bar(done: int, total: int, label: str = "", width: int = BAR_WIDTH) -> str:
    """`[#########.....................]  12/69  label` (no newline)."""
    frac = 0.0 if total <= 0 else min(max(done / total, 0.0), 1.0)
    filled = int(frac * width)
    digits = len(str(max(total, 0)))
    text = f"[{'#' * filled}{'.' * (width - filled)}] {done:>{digits}}/{total}"
    return f"{text}  {label}" if label else text


def feature_label(feature: Mapping[str, Any]) -> str:
    """`F012 OK` / `F013 NOT_MEASURED (tracker: beam broken)` for the progress line."""
    label = f"{feature.get('name', '?')} {feature.get('status', '?')}"
    if feature.get("reason"):
        label += f" ({feature['reason']})"
    return label


SURFACE_NOTE = (
    "surface points: dn only (their in-plane position is where the laser cross met the sheet, "
    "not a property of the body)"
)


def result_table(result: Mapping[str, Any]) -> str:
    """The features of a result as a table (deviations in mm, W), then the verdict line.

    A surface point shows only its deviation along the normal: dx/dy/dz and |d| stay empty."""
    head: tuple[str, ...] = (
        "id",
        "name",
        "kind",
        "robot",
        "post",
        "status",
        "dx",
        "dy",
        "dz",
        "dn",
        "|d|",
        "tol",
    )
    head += ("reason",)
    rows = [head]
    features = result.get("features", [])
    for f in features:
        dev = None if f.get("kind") == "surface" else f.get("deviation_w_mm")
        dist = None if dev is None else math.sqrt(sum(float(v) ** 2 for v in dev))
        rows.append(
            (
                str(f.get("id", "")),
                str(f.get("name", "")),
                str(f.get("kind", "")),
                str(f.get("robot", "")),
                str(f.get("posture", "")),
                str(f.get("status", "")),
                *(_mm(None if dev is None else dev[i]) for i in range(3)),
                _mm(f.get("deviation_normal_mm")),
                _mm(dist, signed=False),
                _mm(f.get("tolerance_mm"), signed=False),
                str(f.get("reason") or ""),
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = [
        "  ".join(
            c.ljust(w) if i < 6 or i == 12 else c.rjust(w)
            for i, (c, w) in enumerate(zip(r, widths, strict=True))
        ).rstrip()
        for r in rows
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    if any(f.get("kind") == "surface" for f in features):
        lines.append(SURFACE_NOTE)
    lines.append("")
    lines.append(result_summary(result))
    return "\n".join(lines)


def result_summary(result: Mapping[str, Any]) -> str:
    """`NOK  body WSM1  cycle 12  66 OK, 2 NOK, 1 NOT_MEASURED  (sim1-000012-WSM1)`."""
    counts = Counter(f.get("status") for f in result.get("features", []))
    parts = ", ".join(f"{counts[s]} {s}" for s in ("OK", "NOK", "NOT_MEASURED"))
    return (
        f"{result.get('verdict', '?')}  body {result.get('body_id', '?')}  cycle "
        f"{result.get('cycle', '?')}  {parts}  ({result.get('result_id', '?')}, finished "
        f"{result.get('finished', '?')})"
    )


def results_listing(results: Sequence[Mapping[str, Any]]) -> str:
    """One summary line per result (in the given order)."""
    if not results:
        return "no results"
    return "\n".join(result_summary(r) for r in results)


def status_text(status: Mapping[str, Any], station: str) -> str:
    """The reply of cmd/status for a person."""
    state = status.get("state", "?")
    reason = status.get("reason")
    lines = [f"station {station}: {state}" + (f" ({reason})" if reason else "")]
    if status.get("cycle") is not None:
        running = state in (State.WAITING_FOR_BODY, State.MEASURING)
        lines.append(f"{'cycle' if running else 'last cycle'}: {status['cycle']}")
    if status.get("run_id") is not None:
        running = state == State.CALIBRATING
        lines.append(
            f"{'calibration run' if running else 'last calibration run'}: {status['run_id']}"
        )
    prompt = status.get("prompt")
    if prompt:
        lines.append(f"waiting for the operator: {prompt_text(prompt)}")
    devices = status.get("devices") or {}
    if devices:
        as_of = status.get("devices_t")
        lines.append(f"devices (health as of {as_of}):" if as_of else "devices:")
        width = max(len(str(n)) for n in devices)
        lines += [f"  {str(n).ljust(width)}  {health_text(h)}" for n, h in sorted(devices.items())]
    calibrations = status.get("calibrations") or {}
    if calibrations:
        lines.append("active calibrations:")
        lines += _per_robot(calibrations, "none")
    sensors = status.get("sensor_calibrations") or {}
    if sensors:
        lines.append("active sensor calibrations:")
        lines += _per_robot(sensors, "none (nominal sensor file)")
    lines += [f"warning: {w}" for w in status.get("warnings") or []]
    alarms = status.get("alarms") or []
    if alarms:
        lines.append(f"SPC alarms (newest {len(alarms)}, newest last):")
        lines += [f"  {alarm_text(a)}" for a in alarms]
    drift = status.get("drift") or {}
    if drift:
        lines.append("drift checks (last per robot):")
        lines += [f"  {drift_line(r, c)}" for r, c in sorted(drift.items())]
    return "\n".join(lines)


def alarm_text(alarm: Mapping[str, Any]) -> str:
    """`F003.X  I rule 1 (1 point beyond 3σ)  body WSM1  +0.311 mm (LCL -0.096, UCL +0.107)`."""
    value, lcl, ucl = (float(alarm.get(k, "nan")) for k in ("value_mm", "lcl_mm", "ucl_mm"))
    return (
        f"{alarm.get('characteristic')}  {alarm.get('chart')} rule {alarm.get('rule')} "
        f"({alarm.get('rule_text')})  body {alarm.get('body_id')}  {value:+.3f} mm "
        f"(LCL {lcl:+.3f}, UCL {ucl:+.3f})"
    )


def health_text(health: Any) -> str:
    """A device's health in a few words: connected or not, non-zero counters, last error.

    Zeros, nulls, empty values, the device's own name and the daemon's monotonic time stamps
    are left out; anything else of a health record is shown as `key=value`.
    """
    if not isinstance(health, Mapping):
        return brief(health)
    words = []
    if "connected" in health:
        words.append("connected" if health["connected"] else "DISCONNECTED")
    rest = {
        k: v
        for k, v in health.items()
        if k not in ("connected", "device") and "monotonic" not in k and not _empty(v)
    }
    text = brief(rest)
    return " ".join([*words, text]) if text else " ".join(words)


def _empty(v: Any) -> bool:
    if isinstance(v, Mapping):
        return all(_empty(x) for x in v.values())
    return v is None or v == 0 or v == "" or v == [] or v is False


def prompt_text(prompt: Mapping[str, Any]) -> str:
    """`[3] r1.plate: Probe sphere S1 with 12 points (attempt 2: residual too high)`."""
    text = f"[{prompt.get('seq', '?')}] {prompt.get('step', '?')}: {prompt.get('text', '')}"
    if prompt.get("attempt", 1) != 1 or prompt.get("redo_reason"):
        text += f" (attempt {prompt.get('attempt')}: {prompt.get('redo_reason') or 'redo'})"
    return text


def calibration_text(robot: str, summary: Mapping[str, Any] | None) -> str:
    """One line for a stored calibration summary of a robot."""
    return f"{robot}: {'not stored' if summary is None else brief(summary)}"


def _per_robot(records: Mapping[str, Any], none_text: str) -> list[str]:
    """One indented line per robot, names padded to one width: its record in brief or
    `none_text`."""
    width = max(len(str(r)) for r in records)
    return [
        f"  {str(r).ljust(width)}  {none_text if s is None else brief(s)}"
        for r, s in sorted(records.items())
    ]


def brief(value: Any) -> str:
    """A compact one-line view: scalars as they are, a mapping as `key=value` of its scalars."""
    if isinstance(value, Mapping):
        items = []
        for k, v in value.items():
            if isinstance(v, Mapping):
                v = ",".join(
                    f"{a}:{_scalar(b)}"
                    for a, b in v.items()
                    if not isinstance(b, Mapping | list) and not _empty(b)
                )
            elif isinstance(v, list):
                if any(isinstance(x, Mapping | list) for x in v):
                    continue
                v = ",".join(_scalar(x) for x in v)
            items.append(f"{k}={_scalar(v)}")
        return " ".join(items)
    return _scalar(value)


def _scalar(v: Any) -> str:
    """Floats to 0.001 (mm: 1 µm) from 1 up, else 4 significant digits."""
    if isinstance(v, float):
        return f"{v:.3f}" if abs(v) >= 1 else f"{v:.4g}"
    return str(v)


def _mm(value: Any, signed: bool = True) -> str:
    if value is None:
        return "-"
    return f"{float(value):+.3f}" if signed else f"{float(value):.3f}"


def drift_line(robot: str, check: Mapping[str, Any] | None) -> str:
    """`r1  check 2026-…  drift 0.012 ± 0.004 mm  threshold 0.06 mm  ok`."""
    if check is None:
        return f"{robot}  no drift check yet"
    verdict = "ok" if check.get("ok") else "RECALIBRATE"
    beyond = " (beyond)" if check.get("beyond") else ""
    return (
        f"{robot}  {check.get('kind')} {check.get('t')}  drift {float(check['drift_mm']):.3f}"
        f" ± {float(check['u_mm']):.3f} mm{beyond}  threshold {float(check['threshold_mm']):g}"
        f" mm  {verdict}"
    )
