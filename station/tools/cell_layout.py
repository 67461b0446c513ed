"""The layout drawing of a cell, read from a world file (mm, degrees in the file).

Offline programming needs only what the drawings and catalogues say: each robot's nominal
install pose, rod and sensor mounting, its nominal model and sensor files, the calibration
joints, the bench-board and drift-plate drawing positions and the CAD feature, artefact and
board files. The simulated cell keeps those next to its truth in one file
(`config/sim/world.toml`); this model reads the `*_design` fields and ignores every other key,
so no truth value (an `*_error` pose, a link error, a noise figure) can reach a program.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from station.config import PoseConfig, load_toml_model

Vec3 = tuple[float, float, float]


class DrawingModel(BaseModel):
    """A section of the world file seen from the drawings: other keys are the truth, ignored."""

    model_config = ConfigDict(extra="ignore", frozen=True)


class RobotLayout(DrawingModel):
    """One robot as drawn: install pose H_w_b, rod key frame H_f_k, sensor in its key H_k_s."""

    name: str
    model_file: str = Field(description="nominal robot model (catalogue DH), relative path")
    sensor_file: str = Field(description="the sensor unit's nominal model, relative path")
    H_w_b_design: PoseConfig
    H_f_k_design: PoseConfig
    H_k_s_design: PoseConfig
    H_w_board_design: PoseConfig | None = None
    calibration_joints_deg: tuple[float, float, float, float, float, float] = Field(
        description="controller joints where the sensor faces the sphere plate / fixed target"
    )


class ReferencePlateLayout(DrawingModel):
    """A drift-check hole plate at its drawing position (centre in W, mm)."""

    robot: str
    centre_design_w_mm: Vec3
    normal: Vec3
    diameter_mm: float = Field(gt=0)


class CellLayout(DrawingModel):
    """The drawing side of a world file."""

    features_file: str
    artefacts_file: str
    boards_file: str | None = None
    robots: list[RobotLayout] = Field(min_length=1)
    reference_artefacts: list[ReferencePlateLayout] = Field(default_factory=list)


def load_cell_layout(path: str | Path) -> CellLayout:
    """Read the layout drawing from a world file; files it names are relative to its folder."""
    return load_toml_model(path, CellLayout)
