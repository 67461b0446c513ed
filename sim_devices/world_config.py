"""Validated truth of the simulated world (`config/sim/world.toml`), mm and degrees.

Every true quantity the estimators later recover and every noise figure lives in the file; this
module only checks its shape. The robot truth terms outside the estimators' model (transmission
error, backlash, link bending, thermal) default to off, so a file without them is the
ideal-model world. A `*_design` pose is what the drawings say (the station may know
it); the true pose is the design composed with the `*_error` pose (true = design · error).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, model_validator

from station.config import PoseConfig, StrictModel, load_toml_model

Vec3 = tuple[float, float, float]
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]


class TrackerTruth(StrictModel):
    """Laser tracker: true pose in W and its noise model (MPE = constant + per-metre term)."""

    H_w_t: PoseConfig
    mpe_constant_mm: NonNegative
    mpe_per_metre_mm: NonNegative
    sigma_per_mpe: Positive = Field(description="1σ per axis as a fraction of the MPE")
    measure_time_s: NonNegative


class ArmPlacement(StrictModel):
    """Where the portable arm stands while a robot's sensor is calibrated."""

    robot: str
    H_w_a: PoseConfig


class ArmTruth(StrictModel):
    """Portable measuring arm: per-point noise, probe ball, placements."""

    sigma_mm: NonNegative
    probe_radius_mm: Positive
    placements: list[ArmPlacement] = Field(min_length=1)


class FixtureTruth(StrictModel):
    """Body fixture: relocation repeatability (its fiducials are in the artefacts file)."""

    relocation_sigma_mm: NonNegative
    relocation_sigma_deg: NonNegative


class BodyTruth(StrictModel):
    """Deviations of real bodies from CAD: a part common to the body type, a part per body."""

    type_deviation_sigma_mm: NonNegative
    body_deviation_sigma_mm: NonNegative
    diameter_sigma_mm: NonNegative
    # The body's thermal growth: its geometry holds at thermal.reference_c and grows by
    # expansion_per_c about fixed_point_mm (body frame: the fixture's primary locating pin).
    expansion_per_c: NonNegative = 0.0
    fixed_point_mm: Vec3 = (0.0, 0.0, 0.0)
    # T_body = T_cell + excess_c (bodies from a paint-free body shop: the hall's air).
    excess_c: float = 0.0


class ReferenceArtefactTruth(StrictModel):
    """A drift-check hole plate fixed in the cell for `robot`: its reamed hole (centre in W at
    the drawing position plus the as-built error, mm), the plate normal and the hole diameter."""

    robot: str
    centre_design_w_mm: Vec3
    centre_error_mm: Vec3 = (0.0, 0.0, 0.0)
    normal: Vec3
    diameter_mm: Positive


class KeyGeometry(StrictModel):
    """Key/pin interface in the key frame K: mating face z = 0 (material below, z < 0), pin hole
    along −z at the origin, keyway slot along +x. Same on the rod, the sensor and the target."""

    face_radius_mm: Positive
    pin_hole_radius_mm: Positive
    pin_hole_depth_mm: Positive
    keyway_width_mm: Positive
    keyway_depth_mm: Positive
    keyway_start_mm: Positive
    keyway_end_mm: Positive
    mount_repeatability_mm: NonNegative
    mount_repeatability_deg: NonNegative


class SpherePlate(StrictModel):
    """Where the sphere plate (geometry in the artefacts file) stands during calibration."""

    H_s_p_design: PoseConfig = Field(description="where the plate stands, seen from the sensor")


class TargetTruth(StrictModel):
    """The calibration target's key and where it is fixed (geometry in the artefacts file)."""

    H_k_g: PoseConfig = Field(description="true target frame in its key frame")
    H_s_g_view: PoseConfig = Field(description="where the target is fixed for the hand-eye step")


class BenchTruth(StrictModel):
    """Calibration bench beside the arm: where the dismounted sensor and target rest (in A)."""

    H_a_s: PoseConfig
    H_a_g: PoseConfig


class LaserPlaneTruth(StrictModel):
    """One true laser plane in S: points p with normal · p = offset_mm."""

    name: str
    normal: Vec3
    offset_mm: float


class SensorUnitTruth(StrictModel):
    """One sensor unit as it is: camera (px), distortion and laser planes (replace the nominal
    file's values; everything else, photometry and working range, is the nominal file's)."""

    fx_px: Positive
    fy_px: Positive
    cx_px: float
    cy_px: float
    k1: float
    k2: float
    p1: float
    p2: float
    k3: float
    lasers: list[LaserPlaneTruth] = Field(min_length=1)


Six = tuple[float, float, float, float, float, float]


class RobotBuild(StrictModel):
    """The robot type as built to the manufacturer's drawing (standard DH, mm and degrees).

    A_i = Rz(θ_i) · Tz(d_i) · Tx(a_i) · Rx(α_i), θ_i = q_i + theta_offset_i; each robot's
    link_errors and joint_zero_offsets_deg come on top. Model joint q = controller_sign ·
    q_ctrl + controller_offset. The sim's own copy of the drawing: the truth never reads the
    station's robot model file or code.
    """

    a_mm: Six
    d_mm: Six
    alpha_deg: Six
    theta_offset_deg: Six
    controller_sign: tuple[Literal[1, -1], ...] = Field(min_length=6, max_length=6)
    controller_offset_deg: Six


class RobotTruth(StrictModel):
    """One robot: install pose, link errors, compliance, repeatability and its tooling."""

    name: str
    model_file: str = Field(
        description="nominal robot model the integrator's offline programs use "
        "(station/tools/offline_programming.py); the truth reads robot_build instead"
    )
    H_w_b_design: PoseConfig
    H_w_b_error: PoseConfig
    link_errors: list[tuple[float, float, float, float, float, float]] = Field(
        min_length=6, max_length=6, description="per link (dx, dy, dz mm, rx, ry, rz deg)"
    )
    joint_zero_offsets_deg: tuple[float, float, float, float, float, float]
    stiffness_knm_per_rad: tuple[Positive, Positive, Positive, Positive, Positive, Positive]
    link_masses_kg: tuple[
        NonNegative, NonNegative, NonNegative, NonNegative, NonNegative, NonNegative
    ]
    link_com_mm: list[Vec3] = Field(
        min_length=6, max_length=6, description="centre of mass of link i in frame i"
    )
    encoder_sigma_deg: NonNegative = Field(description="repeatability the encoders report")
    hidden_sigma_deg: NonNegative = Field(description="repeatability the encoders do not see")
    H_f_k_design: PoseConfig = Field(description="rod key frame on the flange, drawing")
    H_f_k_error: PoseConfig
    H_f_pin_error: PoseConfig = Field(description="rod pin-hole frame vs the kinematic flange")
    H_k_s_design: PoseConfig = Field(description="sensor frame in its key frame, drawing")
    H_k_s_error: PoseConfig
    sensor_file: str
    sensor_truth: SensorUnitTruth | None = Field(
        default=None, description="the unit's true camera and laser planes (None: the file's)"
    )
    H_w_board_design: PoseConfig | None = Field(
        default=None, description="calibration board on the bench in this robot's reach (in W)"
    )
    H_w_board_error: PoseConfig | None = Field(
        default=None, description="how the board truly lies against its set-up drawing"
    )
    flange_smr_f_mm: Vec3 = Field(description="SMR holder on the flange: SMR centre in F")
    calibration_joints_deg: tuple[float, float, float, float, float, float] = Field(
        description="posture where the sensor faces the sphere plate / fixed target"
    )


class RobotTerms(StrictModel):
    """Switches of the robot truth terms the estimators do model (geometry, joint compliance)."""

    geometric_link_errors: bool = True
    gravity_joint_compliance: bool = True


class SensorUnits(StrictModel):
    """Switch of the per-unit sensor truth: on, each robot's `sensor_truth` replaces its nominal
    sensor file in the renderer; off, every sensor is exactly its nominal file (a world for
    tests of plumbing, not of accuracy)."""

    enabled: bool = True


class TransmissionErrorTruth(StrictModel):
    """Angle-dependent joint transmission error: per joint and robot, the amplitudes of
    cos q, sin q (first harmonic) and cos 2q, sin 2q (second) drawn N(0, σ²) from the seed."""

    enabled: bool = False
    first_harmonic_sigma_deg: NonNegative = 0.0
    second_harmonic_sigma_deg: NonNegative = 0.0


class BacklashTruth(StrictModel):
    """Lost motion at the link: the link lags the motor by the half-width, against the
    direction the joint last moved in (the motor-side encoder does not see it)."""

    enabled: bool = False
    half_width_deg: tuple[
        NonNegative, NonNegative, NonNegative, NonNegative, NonNegative, NonNegative
    ] = (0.0,) * 6


class LinkBendingTruth(StrictModel):
    """Cantilever bending of the L and U links under gravity (EI in N·mm²)."""

    enabled: bool = False
    ei_l_n_mm2: Positive = 1e30
    ei_u_n_mm2: Positive = 1e30


class ThermalTruth(StrictModel):
    """Cell temperature over the shift and the arm's warm-up; link growth and zero drift.

    Cell: T_cell(t) = cell_start_c + cell_rise_c_per_h · t; arm: T_cell + warmup_rise_c ·
    (1 − exp(−t / warmup_tau_h)), t the world clock in hours since the shift began. The robots'
    geometry (link lengths, zeros) is true at reference_c; per joint and robot the zero drift
    per kelvin is drawn N(0, σ²) from the seed.
    """

    enabled: bool = False
    reference_c: float = 20.0
    cell_start_c: float = 20.0
    cell_rise_c_per_h: float = 0.0
    warmup_rise_c: float = 0.0
    warmup_tau_h: Positive = 1.0
    expansion_per_c: NonNegative = 0.0
    zero_drift_sigma_deg_per_c: NonNegative = 0.0


class ClockTruth(StrictModel):
    """How far each operation advances the world clock (s): it drives the thermal profile."""

    start_h: NonNegative = 0.0
    move_s: NonNegative = 0.0
    # a move whose largest joint travel is below short_move_deg (an approach hop) takes
    # short_move_s instead of move_s (0: every move takes move_s)
    short_move_deg: NonNegative = 0.0
    short_move_s: NonNegative = 0.0
    image_s: NonNegative = 0.0
    probe_point_s: NonNegative = 0.0


class TrackerSystematics(StrictModel):
    """Laser tracker systematic errors, drawn once from the seed (1σ given): ranging scale and
    zero offset, horizontal-angle encoder eccentricity (cos/sin of the azimuth), vertical index,
    and the error of the air temperature its weather station compensates with (0.95 ppm/K)."""

    enabled: bool = False
    scale_sigma_ppm: NonNegative = 0.0
    range_offset_sigma_mm: NonNegative = 0.0
    angle_sigma_arcsec: NonNegative = 0.0
    air_temperature_error_sigma_c: NonNegative = 0.0


class ArmSystematics(StrictModel):
    """Measuring-arm volumetric error, drawn once from the seed: a length scale and a smooth
    field a_j sin(2π u_j · p / λ + φ_j) per axis j (random directions u_j, phases φ_j)."""

    enabled: bool = False
    scale_sigma_ppm: NonNegative = 0.0
    field_sigma_mm: NonNegative = 0.0
    field_wavelength_mm: Positive = 1000.0


class ArtefactTruth(StrictModel):
    """Artefacts off their certificates: every certified coordinate differs by N(0, (U/2)²),
    U the certificate's expanded uncertainty (config/artefacts.toml), drawn from the seed."""

    enabled: bool = False


class FaultConfig(StrictModel):
    """A fault switched on when station-sim starts (the same switches as its control queryable).

    device: tracker, arm, camera.<robot>, robot.<robot>, plc; fault: the device's switch name.
    """

    device: str
    fault: str
    on: bool | int = True


class WorldConfig(StrictModel):
    """Top level of `config/sim/world.toml`."""

    schema_version: Literal[1] = 1
    seed: int
    station_config: str
    features_file: str
    artefacts_file: str
    boards_file: str | None = Field(default=None, description="certified calibration boards")
    board_truth_file: str | None = Field(default=None, description="the true board (sim only)")
    gravity_mm_s2: float = 9806.65
    tracker: TrackerTruth
    arm: ArmTruth
    fixture: FixtureTruth
    body: BodyTruth
    key: KeyGeometry
    sphere_plate: SpherePlate
    target: TargetTruth
    bench: BenchTruth
    robots: list[RobotTruth] = Field(min_length=1)
    robot_build: RobotBuild
    robot_terms: RobotTerms = Field(default_factory=RobotTerms)
    sensor_units: SensorUnits = Field(default_factory=SensorUnits)
    transmission_error: TransmissionErrorTruth = Field(default_factory=TransmissionErrorTruth)
    backlash: BacklashTruth = Field(default_factory=BacklashTruth)
    link_bending: LinkBendingTruth = Field(default_factory=LinkBendingTruth)
    thermal: ThermalTruth = Field(default_factory=ThermalTruth)
    clock: ClockTruth = Field(default_factory=ClockTruth)
    tracker_systematics: TrackerSystematics = Field(default_factory=TrackerSystematics)
    arm_systematics: ArmSystematics = Field(default_factory=ArmSystematics)
    artefact_truth: ArtefactTruth = Field(default_factory=ArtefactTruth)
    faults: list[FaultConfig] = Field(default_factory=list)
    reference_artefacts: list[ReferenceArtefactTruth] = Field(default_factory=list)

    @model_validator(mode="after")
    def _placements_cover_robots(self) -> WorldConfig:
        names = {r.name for r in self.robots}
        placed = {p.robot for p in self.arm.placements}
        if names - placed:
            raise ValueError(f"arm.placements: no placement for robot(s) {sorted(names - placed)}")
        boards = [r.name for r in self.robots if r.H_w_board_design is not None]
        if boards and (self.boards_file is None or self.board_truth_file is None):
            raise ValueError(
                f"robots {boards} have H_w_board_design: boards_file, board_truth_file required"
            )
        return self


def load_world_config(path: str | Path) -> WorldConfig:
    """Read and validate a world file."""
    return load_toml_model(path, WorldConfig)
