"""The calibration postures file (`config/calibration_postures.toml`): which posture numbers of
every robot's program serve methods 2 and 2c, and the drawings those steps start from."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, model_validator

from station.calibration.base_frame import MIN_POINTS
from station.config import PoseConfig, StrictModel, load_toml_model

Posture = Annotated[int, Field(ge=1, le=65535)]
Vec3 = tuple[float, float, float]


class PostureRange(StrictModel):
    """Consecutive posture numbers `first`, `first + 1`, ... (`count` of them)."""

    first: Posture
    count: int = Field(ge=1)

    @model_validator(mode="after")
    def _fits(self) -> PostureRange:
        if self.first + self.count - 1 > 65535:
            raise ValueError(f"posture numbers {self.first}+{self.count} pass 65535")
        return self

    def numbers(self) -> list[int]:
        return list(range(self.first, self.first + self.count))


class CalibrationPostures(StrictModel):
    """Top level of `config/calibration_postures.toml`: which postures of every robot's program
    serve methods 2 and 2c, and the drawings those steps start from (mm, deg)."""

    schema_version: Literal[1] = 1
    calibration_posture: Posture = Field(
        description="the sensor faces the sphere plate / the target stand (hand-eye, method 2)"
    )
    joint1_sweep: PostureRange = Field(description="joint 1 alone turns, the others hold")
    joint2_sweep: PostureRange = Field(description="joint 2 alone turns, the others hold")
    campaign: PostureRange = Field(description="method-2c tracker campaign")
    campaign_nest: str = Field(description="target nest of the campaign SMR, e.g. N4")
    campaign_smr_f_mm: Vec3 = Field(description="that SMR on the flange (drawing), start value")
    max_identification_rms_mm: float = Field(gt=0, description="campaign residual limit")
    handeye_placements: int = Field(ge=1, description="method 2c: target-stand placements")
    target_view_s_g: PoseConfig = Field(description="target on its stand in S (set-up drawing)")
    sensor_views: PostureRange | None = Field(
        default=None, description="method sensor: the taught views over the bench board"
    )

    @model_validator(mode="after")
    def _disjoint(self) -> CalibrationPostures:
        if self.joint1_sweep.count < MIN_POINTS or self.joint2_sweep.count < MIN_POINTS:
            raise ValueError(f"joint sweeps need at least {MIN_POINTS} postures each")
        seen: dict[int, str] = {self.calibration_posture: "calibration_posture"}
        for name in ("joint1_sweep", "joint2_sweep", "campaign", "sensor_views"):
            numbers = getattr(self, name)
            for n in [] if numbers is None else numbers.numbers():
                if n in seen:
                    raise ValueError(f"{name}: posture {n} is also in {seen[n]}")
                seen[n] = name
        return self


def load_calibration_postures(path: str | Path) -> CalibrationPostures:
    """Read and validate a calibration postures file."""
    return load_toml_model(path, CalibrationPostures)
