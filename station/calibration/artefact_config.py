"""The station's calibration artefacts and acceptance limits (`config/artefacts.toml`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from station.config import StrictModel, load_toml_model

Vec3 = tuple[float, float, float]
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]


class SpherePlateCert(StrictModel):
    """Three standard spheres on a plate, centres in the plate frame P (mm)."""

    radius_mm: Positive
    centers_p_mm: tuple[Vec3, Vec3, Vec3]
    uncertainty_mm: Positive = Field(
        description="certificate's expanded uncertainty (k = 2) of each centre coordinate"
    )


class TargetCert(StrictModel):
    """Calibration target: SMR nest centres, sensor spheres (frame G, mm)."""

    nests_g_mm: list[Vec3] = Field(min_length=4)
    spheres_g_mm: list[Vec3] = Field(min_length=3)
    sphere_radius_mm: Positive
    smr_radius_mm: Positive
    uncertainty_mm: Positive = Field(
        description="certificate's expanded uncertainty (k = 2) of each nest/sphere coordinate"
    )

    def nests(self) -> dict[str, np.ndarray]:
        """Nests by name N1, N2, ..."""
        return {f"N{i + 1}": np.array(p) for i, p in enumerate(self.nests_g_mm)}


class FixtureCert(StrictModel):
    """Tracker fiducial nests of the fixture: SMR centres in W (mm)."""

    fiducials_w_mm: list[Vec3] = Field(min_length=4)
    uncertainty_mm: Positive = Field(
        description="survey's expanded uncertainty (k = 2) of each fiducial coordinate"
    )

    def fiducials(self) -> dict[str, np.ndarray]:
        """Fiducials by name F1, F2, ..."""
        return {f"F{i + 1}": np.array(p) for i, p in enumerate(self.fiducials_w_mm)}


class Limits(StrictModel):
    """Acceptance limits of the calibration steps (mm, deg)."""

    fiducial_residual_mm: Positive
    nest_residual_mm: Positive
    arm_sphere_rms_mm: Positive
    sensor_sphere_registration_rms_mm: Positive
    min_sphere_triangle_angle_deg: Positive
    key_max_x_uncertainty_deg: Positive


class KeyInterface(StrictModel):
    """The key/pin interface of rod, sensor and target: its stated re-mounting repeatability,
    1σ per axis at the key's origin (translation mm, rotation deg)."""

    mount_repeatability_mm: NonNegative
    mount_repeatability_deg: NonNegative


class ArtefactConfig(StrictModel):
    """Top level of `config/artefacts.toml`."""

    schema_version: Literal[1] = 1
    sphere_plate: SpherePlateCert
    target: TargetCert
    fixture: FixtureCert
    limits: Limits
    key: KeyInterface | None = None


def load_artefacts(path: str | Path) -> ArtefactConfig:
    """Read and validate an artefacts file."""
    return load_toml_model(path, ArtefactConfig)
