"""Thermal compensation of a robot's calibration: the model brought from the cell temperature
the calibration was taken at to the one the line PLC reports now (mm, °C, 1/K).

A kinematic calibration (methods 2 and 2c: `Method2Calibration`) holds the robot model its
campaign identified at T_cal (the record's `temperature.cell_c`); at T the links are longer by
1 + α (T − T_cal) (`station.kinematics.thermal`), α the links' material from the robot model
file (`[robot] link_expansion_per_c`, with its source). The base frame, the hand-eye and the
joint zeros stay as calibrated: a thermal drift of the joint zeros is not estimated (one
campaign at one temperature cannot tell it from the zeros themselves). Method 1 stores a pose
per posture and no robot model, so its poses are not compensated. Every result says which
(`statement`).

The temperature is the PLC's cell air (register 30), not the arm's: an arm warming up above
the air (motors, gears) is not seen by it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from station.calibration.method2 import Method2Calibration
from station.kinematics.thermal import grown, link_scale

# A cell temperature outside this range is a sensor fault, not a hall: not compensated.
PLAUSIBLE_CELL_C = (0.0, 50.0)
TEMPERATURE_SOURCE = "line PLC CELL_AIR_T (register 30)"
ZERO_DRIFT = "not estimated: the campaign is taken at one temperature"


def record_temperature(start_c: float | None, end_c: float | None) -> dict[str, Any]:
    """The `temperature` block a calibration record stores: the PLC's cell air at the start
    and the end of the procedure and their mean (`cell_c`, None when either is missing)."""
    mean = None if start_c is None or end_c is None else 0.5 * (start_c + end_c)
    return {"cell_c": mean, "start_c": start_c, "end_c": end_c, "source": TEMPERATURE_SOURCE}


@dataclass(frozen=True)
class RobotThermal:
    """How one robot's active calibration is brought to the cell temperature now.

    enabled: `[quality.temperature] compensate_robots`; expansion_per_c / source: the robot
    model file's (None: not stated); calibrated_c: the record's cell temperature (None: the
    record has none); kinematic: the record's model (None: method 1, no model)."""

    robot: str
    enabled: bool
    expansion_per_c: float | None
    source: str
    calibrated_c: float | None
    kinematic: Method2Calibration | None

    def why_not(self, cell_c: float | None) -> str | None:
        """Why the calibration is not compensated at `cell_c` (None: it is)."""
        if not self.enabled:
            return "robot compensation off ([quality.temperature] compensate_robots = false)"
        if self.kinematic is None:
            return "method 1 stores poses, not a robot model: nothing to scale"
        if self.expansion_per_c is None:
            return "the robot model file states no link_expansion_per_c"
        if self.calibrated_c is None:
            return "the calibration record has no cell temperature"
        if cell_c is None:
            return "no valid cell temperature from the PLC"
        lo, hi = PLAUSIBLE_CELL_C
        if not (math.isfinite(cell_c) and lo <= cell_c <= hi):
            return f"cell temperature {cell_c:.2f} °C outside {lo:g}..{hi:g} °C"
        return None

    def scale(self, cell_c: float | None) -> float | None:
        """The link-length factor from the calibration's temperature to `cell_c` (None: not
        compensated, see `why_not`)."""
        alpha, t_cal = self.expansion_per_c, self.calibrated_c
        if self.why_not(cell_c) is not None or alpha is None or t_cal is None or cell_c is None:
            return None
        return link_scale(alpha, cell_c, t_cal)

    def at(self, cell_c: float | None) -> Method2Calibration | None:
        """The kinematic calibration with its links grown to `cell_c` (None: not compensated,
        see `why_not`)."""
        s = self.scale(cell_c)
        if s is None or self.kinematic is None:
            return None
        return dataclasses.replace(self.kinematic, model=grown(self.kinematic.model, s))

    def statement(self, cell_c: float | None) -> dict[str, Any]:
        """The `thermal` block of the calibration every result of this robot carries."""
        reason = self.why_not(cell_c)
        return {
            "compensated": reason is None,
            "reason": reason,
            "calibrated_cell_c": self.calibrated_c,
            "cell_c": cell_c,
            "link_expansion_per_c": self.expansion_per_c,
            "link_expansion_source": self.source,
            "link_scale": self.scale(cell_c),
            "joint_zero_drift": ZERO_DRIFT,
        }


def robot_thermal(
    robot: str,
    record: dict[str, Any],
    enabled: bool,
    expansion_per_c: float | None,
    source: str,
) -> RobotThermal:
    """The RobotThermal of `robot`'s stored record (a checked global calibration record)."""
    temperature = record.get("temperature")
    calibrated = temperature.get("cell_c") if isinstance(temperature, dict) else None
    kinematic = None
    if record.get("method") in ("kinematic", "kinematic_compensated"):
        kinematic = Method2Calibration.from_dict(record["robots"][robot]["calibration"])
    return RobotThermal(
        robot,
        enabled,
        expansion_per_c,
        source,
        None if calibrated is None else float(calibrated),
        kinematic,
    )
