"""Results at the reference temperature (ISO 1: 20 °C), pure.

A steel body measured at T_body is larger than at 20 °C by the factor 1 + α (T_body − 20 °C)
about the point the fixture holds it by (`fixed_point_w_mm`, body frame W): the primary locating
pin does not move, everything else grows away from it. A point measured at T_body is brought
to 20 °C by p20 = c + (p − c) / (1 + α ΔT). mm, °C, α in 1/K.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from station.config import TemperatureSection

# A body temperature outside this range is not a body in a hall: a sensor fault, not compensated.
PLAUSIBLE_BODY_C = (0.0, 50.0)


@dataclass(frozen=True)
class Temperatures:
    """What the line PLC reports (°C); None where its sensor is not valid."""

    cell_c: float | None
    body_c: float | None


@dataclass(frozen=True)
class Compensation:
    """How results are brought to `reference_c`: on or off, the body's expansion coefficient
    (1/K) and the fixed point of the growth (W, mm)."""

    enabled: bool
    expansion_per_c: float
    fixed_point_w_mm: Sequence[float]
    reference_c: float = 20.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.expansion_per_c) and 0 <= self.expansion_per_c < 1e-3):
            raise ValueError(f"expansion_per_c: {self.expansion_per_c!r} is not in [0, 1e-3) 1/K")
        if len(self.fixed_point_w_mm) != 3:
            raise ValueError("fixed_point_w_mm: expected 3 coordinates (mm)")

    def why_not(self, t: Temperatures) -> str | None:
        """Why a result at these temperatures is not compensated (None: it is)."""
        if not self.enabled:
            return "compensation off ([quality.temperature] compensate = false)"
        if t.body_c is None:
            return "no valid body temperature from the PLC"
        lo, hi = PLAUSIBLE_BODY_C
        if not lo <= t.body_c <= hi:
            return f"body temperature {t.body_c:.2f} °C outside {lo:g}..{hi:g} °C"
        return None

    def scale(self, body_c: float) -> float:
        """1 + α (T_body − T_ref): how much larger the body is than at the reference."""
        return 1.0 + self.expansion_per_c * (body_c - self.reference_c)

    def to_reference(self, p_w_mm: np.ndarray, body_c: float) -> np.ndarray:
        """A point (or N×3 points) measured at body_c, at the reference temperature (W, mm)."""
        c = np.asarray(self.fixed_point_w_mm, float)
        return np.asarray(c + (np.asarray(p_w_mm, float) - c) / self.scale(body_c))

    def statement(self, t: Temperatures) -> dict[str, Any]:
        """The temperature block every result carries (JSON-ready)."""
        reason = self.why_not(t)
        return {
            "cell_c": t.cell_c,
            "body_c": t.body_c,
            "reference_c": self.reference_c,
            "compensated": reason is None,
            "reason": reason,
            "expansion_per_c": self.expansion_per_c,
            "fixed_point_w_mm": [float(v) for v in self.fixed_point_w_mm],
        }


def compensation_of(section: TemperatureSection) -> Compensation:
    """The Compensation of a `[quality.temperature]` config section."""
    return Compensation(
        section.compensate, section.expansion_per_c, section.fixed_point_w_mm, section.reference_c
    )
