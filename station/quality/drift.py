"""Drift of a robot since its calibration, from a reference artefact (pure statistics).

A check measures the artefact's hole `repeats` times, the robot leaving and re-approaching the
measuring posture each time (its repeatability is in the scatter). The reference is the first
check after the robot's calibration was activated. The drift is the 3D distance between the
mean centre now and the reference mean (W, mm); its standard uncertainty comes from the two
scatters. A robot is flagged when its drift exceeds `threshold_mm` in `consecutive` checks in a
row (one noisy check does not recalibrate a robot); the first flagged check raises the alarm.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


class DriftError(ValueError):
    """Unusable check data (too few repeats, non-finite points); the message names it."""


@dataclass(frozen=True)
class DriftSettings:
    """threshold_mm: drift beyond which a check counts as beyond; consecutive: how many beyond
    checks in a row raise the alarm."""

    threshold_mm: float
    consecutive: int = 2

    def __post_init__(self) -> None:
        if not (math.isfinite(self.threshold_mm) and self.threshold_mm > 0):
            raise DriftError(f"threshold_mm: {self.threshold_mm!r} must be > 0")
        if self.consecutive < 1:
            raise DriftError(f"consecutive: {self.consecutive!r} must be >= 1")


@dataclass(frozen=True)
class Centre:
    """The mean of repeated centre measurements (W, mm) and the standard deviation of one
    measurement per axis (zeros for a single repeat)."""

    mean_mm: np.ndarray
    sigma_mm: np.ndarray
    n: int

    @classmethod
    def of(cls, points_mm: Sequence[Sequence[float]]) -> Centre:
        P = np.asarray(points_mm, float)
        if P.ndim != 2 or P.shape[1] != 3 or len(P) < 1:
            raise DriftError(f"points: expected n × 3 centres (mm), got shape {P.shape}")
        if not np.isfinite(P).all():
            raise DriftError("points: a centre is not finite")
        sigma = P.std(axis=0, ddof=1) if len(P) > 1 else np.zeros(3)
        return cls(P.mean(axis=0), sigma, len(P))


@dataclass(frozen=True)
class Drift:
    """One check against the reference: the drift vector and its length (mm), the length's
    standard uncertainty from the scatters (mm), beyond the threshold or not."""

    vector_mm: np.ndarray
    drift_mm: float
    u_mm: float
    beyond: bool


def drift(check: Centre, reference: Centre, settings: DriftSettings) -> Drift:
    """The check's drift from the reference (see the module docstring)."""
    v = check.mean_mm - reference.mean_mm
    d = float(np.linalg.norm(v))
    var_axis = check.sigma_mm**2 / check.n + reference.sigma_mm**2 / reference.n
    # the length's variance along the drift direction (isotropic mean when there is no drift)
    u = float(np.sqrt((v / d) ** 2 @ var_axis)) if d > 0 else float(np.sqrt(var_axis.mean()))
    return Drift(v, d, u, d > settings.threshold_mm)


def alarm_due(beyond_history: Sequence[bool], settings: DriftSettings) -> bool:
    """True when the latest `consecutive` checks (oldest first in the history) are all beyond
    and the one before them was not (the alarm is raised once per excursion)."""
    k = settings.consecutive
    if len(beyond_history) < k or not all(beyond_history[-k:]):
        return False
    return len(beyond_history) == k or not beyond_history[-k - 1]


def flagged(beyond_history: Sequence[bool], settings: DriftSettings) -> bool:
    """The robot needs recalibration: its latest `consecutive` checks are all beyond."""
    k = settings.consecutive
    return len(beyond_history) >= k and all(beyond_history[-k:])
