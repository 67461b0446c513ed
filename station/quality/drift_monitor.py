"""Drift checks per robot, stored: the reference after each calibration, every check against
it, and the alarm that names the robot to recalibrate (statistics in `station.quality.drift`).

The first check of a robot measured with a calibration other than its stored reference's
becomes the new reference (drift 0 by definition): the daemon takes one right after a
calibration is stored or activated. Records live in `drift.json` in the state dir (written
whole, atomically), so references and histories survive a restart. mm, UTC ISO times.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from station.quality.alarms import calibration_key
from station.quality.drift import Centre, DriftSettings, alarm_due, drift, flagged

DRIFT_FILE = "drift.json"
DRIFT_SCHEMA = 1
CHECKS_KEPT = 500  # per robot, newest kept


def calibration_of(calibration: Mapping[str, Any] | None) -> str:
    """`posture#3`: the calibration a check was measured with (`none` without one), named as
    the SPC names a feature's (`station.quality.alarms.calibration_key`)."""
    return calibration_key({"calibration": calibration})


class DriftMonitor:
    """The drift records of every robot (see the module docstring)."""

    def __init__(self, state_dir: Path, settings: DriftSettings) -> None:
        self.path = Path(state_dir) / DRIFT_FILE
        self.settings = settings
        self.robots: dict[str, dict[str, Any]] = {}
        if self.path.exists():
            data = json.loads(self.path.read_text())
            if data.get("schema") != DRIFT_SCHEMA:
                raise ValueError(f"{self.path}: schema {data.get('schema')!r}, expected 1")
            self.robots = data["robots"]

    def needs_reference(self, robot: str, calibration: Mapping[str, Any] | None) -> bool:
        """No reference yet for the robot's active calibration."""
        ref = self.robots.get(robot, {}).get("reference")
        return ref is None or ref["calibration"] != calibration_of(calibration)

    def record(
        self,
        robot: str,
        calibration: Mapping[str, Any] | None,
        points_w_mm: Sequence[Sequence[float]],
        t: str,
        trigger: str,
    ) -> tuple[dict[str, Any], bool]:
        """Store one check (the centres of its repeats, W mm); returns (the check, whether it
        raises the alarm). trigger: what asked for it (command, schedule, calibration)."""
        centre = Centre.of(points_w_mm)
        cal = calibration_of(calibration)
        entry = self.robots.setdefault(robot, {"reference": None, "checks": []})
        s = self.settings
        base = {
            "robot": robot,
            "t": t,
            "trigger": trigger,
            "calibration": cal,
            "centre_w_mm": centre.mean_mm.tolist(),
            "sigma_mm": centre.sigma_mm.tolist(),
            "repeats": centre.n,
            "threshold_mm": s.threshold_mm,
            "consecutive": s.consecutive,
        }
        if self.needs_reference(robot, calibration):
            entry["reference"] = base
            entry["checks"] = []
            check = {**base, "kind": "reference", "drift_mm": 0.0, "drift_w_mm": [0.0] * 3}
            check.update(u_mm=0.0, beyond=False, ok=True, alarm=False)
            entry["checks"].append(check)
            self._save()
            return check, False
        ref = entry["reference"]
        reference = Centre(
            np.asarray(ref["centre_w_mm"], float),
            np.asarray(ref["sigma_mm"], float),
            ref["repeats"],
        )
        d = drift(centre, reference, s)
        history = [c["beyond"] for c in entry["checks"] if c["kind"] == "check"] + [d.beyond]
        alarm = alarm_due(history, s)
        check = {
            **base,
            "kind": "check",
            "reference_t": ref["t"],
            "drift_mm": d.drift_mm,
            "drift_w_mm": d.vector_mm.tolist(),
            "u_mm": d.u_mm,
            "beyond": d.beyond,
            "ok": not flagged(history, s),
            "alarm": alarm,
        }
        entry["checks"] = (entry["checks"] + [check])[-CHECKS_KEPT:]
        self._save()
        return check, alarm

    def last(self, robot: str) -> dict[str, Any] | None:
        """The robot's latest check (None before its first)."""
        checks = self.robots.get(robot, {}).get("checks") or []
        return checks[-1] if checks else None

    def history(self, robot: str) -> list[dict[str, Any]]:
        return list(self.robots.get(robot, {}).get("checks") or [])

    def _save(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"schema": DRIFT_SCHEMA, "robots": self.robots}, indent=1))
        os.replace(tmp, self.path)
