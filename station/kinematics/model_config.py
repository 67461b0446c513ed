"""Robot model files (TOML or JSON): DH table, joint limits, controller convention, tool.

Units in the file: mm and degrees. One `[[joints]]` entry per joint, base to flange. Link i is

    A_i = Rz(theta_i) · Tz(d_i) · Tx(a_i) · Rx(alpha_i) · Ry(beta_i),
    theta_i = q_i + theta_offset_i,

standard Denavit-Hartenberg (paper eq. 5) when beta_i = 0. `beta_deg` is the Hayati rotation about
the new y axis, used for links whose neighbouring joint axes are (nearly) parallel, where standard
DH is ill-conditioned; identified models carry it. The controller reports joint angles q_ctrl;
the model's joint angle is `q = controller_sign · q_ctrl + controller_offset`.

`[tool]` (optional) is the flange-to-tool transform H_f_tool: translation `xyz_mm` and rotation
`rpy_deg` = (roll, pitch, yaw) with R = Rz(yaw)·Ry(pitch)·Rx(roll).

Gravity compliance (optional, all zero by default): `mass_kg` and `com_mm` are the nominal mass
of link i and its centre of mass in frame i (from the manufacturer's data and the tooling
drawings); they give the gravity torque τ_i(q) about each joint (base z up). A joint with
`compliance_urad_per_nm` c_i deflects by Δq_i = c_i · τ_i(q) (µrad per N·m); the kinematic
identification estimates c_i for the joints marked `identify_compliance`.

Joint-angle harmonics (optional, zero by default): the link angle is
`q_i + h_i(q_i)` with `h_i = c1 cos q_i + s1 sin q_i + c2 cos 2q_i + s2 sin 2q_i`, the once- and
twice-per-revolution transmission error of the joint's gear and encoder eccentricity;
`harmonics_deg = [c1, s1, c2, s2]`, identified for the joints marked `identify_harmonics`.
The gravity deflection is taken at q + h(q).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, model_validator

from station.config import ConfigError, StrictModel, load_toml_model, validate
from station.toml_out import toml_value

Number = Annotated[float, Field(strict=True, allow_inf_nan=False)]


class JointConfig(StrictModel):
    """One joint and the link that follows it (mm, deg)."""

    name: str = Field(min_length=1)
    a_mm: Number
    d_mm: Number
    alpha_deg: Number
    theta_offset_deg: Number = 0.0
    beta_deg: Number = 0.0
    min_deg: Number
    max_deg: Number
    controller_sign: Literal[1, -1] = 1
    controller_offset_deg: Number = 0.0
    mass_kg: Number = Field(default=0.0, ge=0.0)
    com_mm: tuple[Number, Number, Number] = (0.0, 0.0, 0.0)
    compliance_urad_per_nm: Number = 0.0
    identify_compliance: bool = False
    harmonics_deg: tuple[Number, Number, Number, Number] = (0.0, 0.0, 0.0, 0.0)
    identify_harmonics: bool = False

    @model_validator(mode="after")
    def _limits_ordered(self) -> JointConfig:
        if not self.min_deg < self.max_deg:
            raise ValueError(
                f"joint {self.name}: min_deg ({self.min_deg}) must be below max_deg "
                f"({self.max_deg})"
            )
        return self


class ToolConfig(StrictModel):
    """Flange-to-tool transform H_f_tool (mm, deg)."""

    xyz_mm: tuple[Number, Number, Number]
    rpy_deg: tuple[Number, Number, Number] = (0.0, 0.0, 0.0)


class RobotSection(StrictModel):
    """Identity of the model."""

    name: str = Field(min_length=1)
    description: str = ""
    repeatability_mm: Number | None = Field(
        default=None, gt=0.0, description="ISO 9283 pose repeatability RP (datasheet), mm"
    )
    link_expansion_per_c: Number | None = Field(
        default=None,
        ge=0.0,
        lt=1e-4,
        description="linear expansion of the links' material (1/K): the station's thermal "
        "compensation of the robot model (None: not compensated)",
    )
    link_expansion_source: str = Field(
        default="", description="where link_expansion_per_c comes from (material, handbook)"
    )

    @model_validator(mode="after")
    def _expansion_sourced(self) -> RobotSection:
        if self.link_expansion_per_c is not None and not self.link_expansion_source.strip():
            raise ValueError("link_expansion_per_c needs its link_expansion_source")
        return self


class RobotModelConfig(StrictModel):
    """Top level of a robot model file."""

    schema_version: Literal[1] = 1
    robot: RobotSection
    joints: list[JointConfig] = Field(min_length=1)
    tool: ToolConfig | None = None


def load_robot_config(path: str | Path) -> RobotModelConfig:
    """Read and validate a robot model file (`.toml` or `.json`); errors raise ConfigError."""
    path = Path(path)
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(path.read_bytes().decode("utf-8"))
        except FileNotFoundError:
            raise ConfigError([f"{path}: file not found"]) from None
        except json.JSONDecodeError as exc:
            raise ConfigError([f"{path}: JSON syntax error: {exc}"]) from None
        except UnicodeDecodeError as exc:
            problem = f"not UTF-8 text (byte {exc.start}: {exc.reason})"
            raise ConfigError([f"{path}: {problem}"]) from None
        except RecursionError:
            raise ConfigError([f"{path}: JSON nested too deeply"]) from None
        except OSError as exc:
            raise ConfigError([f"{path}: cannot read: {exc.strerror or exc}"]) from None
        if not isinstance(data, dict):
            raise ConfigError([f"{path}: (top level): expected a table, got {type(data).__name__}"])
        return validate(str(path), data, RobotModelConfig)
    return load_toml_model(path, RobotModelConfig)


def robot_config_to_toml(config: RobotModelConfig, header: str = "") -> str:
    """TOML text of a robot model; `header` lines become leading comments."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    lines += [f"schema_version = {config.schema_version}", "", "[robot]"]
    robot = config.robot.model_dump(exclude_none=True)
    lines += [f"{k} = {toml_value(v)}" for k, v in robot.items()]
    for joint in config.joints:
        lines += ["", "[[joints]]"]
        lines += [f"{k} = {toml_value(v)}" for k, v in joint.model_dump().items()]
    if config.tool is not None:
        lines += ["", "[tool]"]
        lines += [f"{k} = {toml_value(v)}" for k, v in config.tool.model_dump().items()]
    return "\n".join(lines) + "\n"


def save_robot_config(config: RobotModelConfig, path: str | Path, header: str = "") -> None:
    """Write a robot model file; `.json` writes JSON, anything else TOML."""
    path = Path(path)
    if path.suffix.lower() == ".json":
        path.write_text(config.model_dump_json(indent=2) + "\n")
    else:
        path.write_text(robot_config_to_toml(config, header))
