"""Quality record and reason codes shared by every vision measurement."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class Reason(StrEnum):
    """Why a measurement failed (a failed measurement carries a reason, never a number)."""

    NO_STRIPE = "NO_STRIPE"  # too few stripe points of one or both lasers
    SATURATED = "SATURATED"  # too many stripe peaks clipped at 255
    HOLE_NOT_FOUND = "HOLE_NOT_FOUND"  # no dark region of the nominal hole's size
    PARTIAL_EDGE = "PARTIAL_EDGE"  # hole cut by the image border or too little of its edge found
    LOW_CONTRAST = "LOW_CONTRAST"  # the edge (sheet vs hole) is too faint
    DIAMETER_MISMATCH = "DIAMETER_MISMATCH"  # found a hole, not of the nominal diameter
    FIT_FAILED = "FIT_FAILED"  # a geometric fit was degenerate or its residual too large
    SPHERE_NOT_FOUND = "SPHERE_NOT_FOUND"  # fewer spheres than expected cut by the stripes


@dataclass(frozen=True)
class Quality:
    """Evidence of a measurement (None where a figure does not apply or was not reached).

    stripe_points: stripe centres triangulated in the working range; points_used: points in the
    final fit (edge points for a hole, stripe points otherwise); residual_rms_mm: RMS of that fit;
    plane_rms_mm: RMS of the surface plane; saturated_fraction: stripe peaks clipped at 255;
    contrast_dn: median edge step; diameter_error_mm: measured minus nominal; edge_coverage: share
    of the edge profiles that gave an edge point; detail: a sentence for the operator.
    """

    reason: Reason | None = None
    stripe_points: int = 0
    points_used: int = 0
    residual_rms_mm: float | None = None
    plane_rms_mm: float | None = None
    saturated_fraction: float | None = None
    contrast_dn: float | None = None
    diameter_error_mm: float | None = None
    edge_coverage: float | None = None
    detail: str = ""

    @property
    def ok(self) -> bool:
        """True when the measurement succeeded."""
        return self.reason is None
