"""The feature list of a body type: nominal (CAD) geometry in W, tolerances, robot and posture.

`config/features.toml` has one `[[features]]` table per feature. Positions are in the car-body
frame W (mm); `normal` is the outward unit surface normal in W. A feature is measured by one robot
at one posture of its program (`posture` is the number the robot controller selects).
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from station.config import StrictModel, UnitVector, load_toml_model


class Feature(StrictModel):
    """One feature: a hole (centre, normal, diameter) or a surface point (point, normal)."""

    id: int = Field(ge=1)
    name: str = Field(pattern=r"^[A-Za-z0-9_-]{1,32}$")
    kind: Literal["hole", "surface"]
    nominal_mm: tuple[float, float, float]
    normal: UnitVector
    diameter_mm: float | None = Field(default=None, gt=0)
    tolerance_mm: float = Field(gt=0, description="± limit of the deviation (3D for holes)")
    normal_tolerance_mm: float = Field(gt=0, description="± limit along the normal")
    robot: str
    posture: int = Field(ge=1)

    @model_validator(mode="after")
    def _diameter_for_holes(self) -> Feature:
        if self.kind == "hole" and self.diameter_mm is None:
            raise ValueError(f"feature {self.name}: a hole needs diameter_mm")
        if self.kind == "surface" and self.diameter_mm is not None:
            raise ValueError(f"feature {self.name}: a surface point has no diameter_mm")
        return self

    @property
    def nominal(self) -> np.ndarray:
        return np.array(self.nominal_mm)


class FeatureList(StrictModel):
    """Top level of a features file."""

    schema_version: Literal[1] = 1
    body_type: str
    features: list[Feature] = Field(min_length=1)

    @model_validator(mode="after")
    def _unique(self) -> FeatureList:
        for attr in ("id", "name"):
            values = [getattr(f, attr) for f in self.features]
            dupes = sorted({v for v in values if values.count(v) > 1})
            if dupes:
                raise ValueError(f"feature {attr}s must be unique, repeated: {dupes}")
        pairs = [(f.robot, f.posture) for f in self.features]
        dupes = sorted({p for p in pairs if pairs.count(p) > 1})
        if dupes:
            raise ValueError(f"two features share a robot posture: {dupes}")
        return self

    @cached_property
    def by_id(self) -> dict[int, Feature]:
        return {f.id: f for f in self.features}

    def for_robot(self, robot: str) -> list[Feature]:
        """The robot's features in posture order."""
        return sorted((f for f in self.features if f.robot == robot), key=lambda f: f.posture)


def load_features(path: str | Path) -> FeatureList:
    """Read and validate a features file."""
    return load_toml_model(path, FeatureList)
