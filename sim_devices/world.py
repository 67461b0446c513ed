"""The simulated world: ground truth of the cell and the operations the sim devices need.

Everything is driven by `config/sim/world.toml` (see `world_config`). The world holds the state a
real cell has — robot joints, what is mounted on each rod, where the SMR sits, which body is in
the fixture — and answers what an instrument would see, with the noise from its datasheet.
Randomness comes from named streams of one seed, so the same seed gives the same world and, for
the same sequence of calls, the same noise. Frames and units as in DESIGN.md (mm, rad inside).
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from sim_devices.board_render import BoardTruth, SensorTruth, load_board_truth, render_board
from sim_devices.camera_render import render_hole, render_spheres, render_surface
from sim_devices.sim_camera import SimLights
from sim_devices.truth_robot import TruthRobot
from sim_devices.world_config import (
    ArmSystematics,
    KeyGeometry,
    RobotTruth,
    SensorUnitTruth,
    WorldConfig,
    load_world_config,
)
from station.calibration.artefact_config import ArtefactConfig, load_artefacts
from station.features import Feature, load_features
from station.geometry import (
    compose,
    from_axis_angle,
    invert,
    make_transform,
    plane_basis,
    transform_points,
    transform_vectors,
    translation,
)
from station.vision.sensor import SensorModel, load_sensor_model

Tool = Literal["sensor", "target"]
KeyOwner = Literal["sensor", "target", "rod"]
KeySurface = Literal["face", "pin", "keyway_left", "keyway_right"]
# The plate under the spheres (posts 10 mm high): its surface in the plate frame P.
PLATE_SURFACE_Z_MM = -15.0
# A joint that moved less than this (0.005°, well above the stopping scatter) keeps its flank.
_FLANK_CHANGE_RAD = np.radians(0.005)


class WorldError(RuntimeError):
    """An operation the physical cell would not allow in its current state (says which)."""


class BeamBlocked(WorldError):
    """No SMR where the tracker is pointed: target missing / beam broken."""


@dataclass
class BodyInFixture:
    """The body now in the fixture: its relocation and its true features in W, at the reference
    temperature (`centres_ref_w_mm`) and now (`centre_w`, `centres_w_mm`: grown by the body's
    temperature about the fixture's fixed point, `scale()` = 1 + α ΔT)."""

    body_id: str
    H_w_body: np.ndarray
    centres_ref_w_mm: dict[int, np.ndarray]
    normals_w: dict[int, np.ndarray]
    diameters_mm: dict[int, float]
    fixed_point_w_mm: np.ndarray
    scale: Callable[[], float]

    def centre_w(self, feature_id: int) -> np.ndarray:
        """True centre of a feature in W now (mm)."""
        c = self.fixed_point_w_mm
        return c + (self.centres_ref_w_mm[feature_id] - c) * self.scale()

    @property
    def centres_w_mm(self) -> dict[int, np.ndarray]:
        """True centres in W now, by feature id (mm)."""
        return {i: self.centre_w(i) for i in self.centres_ref_w_mm}


@dataclass(frozen=True)
class ReferenceHole:
    """A drift-check artefact's hole: true centre and normal in W, diameter (mm)."""

    robot: str
    centre_w_mm: np.ndarray
    normal_w: np.ndarray
    diameter_mm: float


@dataclass
class RobotState:
    """A robot's truth and its current state (joints in the model convention, rad)."""

    truth: TruthRobot
    config: RobotTruth
    sensor: SensorModel
    H_f_k: np.ndarray
    H_k_s: np.ndarray
    q_link_rad: np.ndarray
    q_reported_rad: np.ndarray
    # Direction (±1 per joint) each joint last moved in: which flank the backlash rests on.
    approach: np.ndarray = field(default_factory=lambda: np.ones(6))
    mounted: Tool | None = "sensor"
    H_mount_error: np.ndarray = field(default_factory=lambda: np.eye(4))
    H_settle: np.ndarray = field(default_factory=lambda: np.eye(4))


class World:
    """Truth model of one cell. Not thread-safe: the sim devices call it from one event loop."""

    def __init__(self, config: WorldConfig, base_dir: Path) -> None:
        self.config = config
        self._streams: dict[str, np.random.Generator] = {}
        self.features = load_features(base_dir / config.features_file)
        # The artefacts as certified, and as they truly are (within the certificates' U).
        self.certificate = load_artefacts(base_dir / config.artefacts_file)
        self.artefacts = self._true_artefacts()
        self._tracker_sys = self._stream("tracker-systematic").normal(size=6)
        self._arm_sys = _ArmField.draw(config.arm_systematics, self._stream("arm-systematic"))
        self.robots: dict[str, RobotState] = {}
        for rc in config.robots:
            build = config.robot_build
            truth = TruthRobot.from_config(rc, build, config, self._stream(f"truth-{rc.name}"))
            q0 = truth.joints_from_controller(np.radians(rc.calibration_joints_deg))
            self.robots[rc.name] = RobotState(
                truth=truth,
                config=rc,
                sensor=true_sensor(
                    load_sensor_model(base_dir / rc.sensor_file),
                    rc.sensor_truth if config.sensor_units.enabled else None,
                ),
                H_f_k=compose(rc.H_f_k_design.H, rc.H_f_k_error.H),
                H_k_s=compose(rc.H_k_s_design.H, rc.H_k_s_error.H),
                q_link_rad=q0.copy(),
                q_reported_rad=q0.copy(),
            )
        self.board: BoardTruth | None = None
        if config.boards_file is not None and config.board_truth_file is not None:
            self.board = load_board_truth(
                base_dir / config.boards_file, base_dir / config.board_truth_file
            )
        for name in self.robots:  # cameras render in worker threads: no lazy creation there
            self._rng(f"camera-{name}")
        self.clock_s = 3600.0 * config.clock.start_h
        self.H_w_t = config.tracker.H_w_t.H
        self.H_k_g = config.target.H_k_g.H
        self.smr_at: tuple[str, ...] | None = None
        self.arm_robot = config.arm.placements[0].robot
        self.sensor_on_bench: str | None = None
        self.target_at: tuple[str, str] = ("bench", "")
        self.H_w_g_stand: np.ndarray | None = None
        self.body: BodyInFixture | None = None
        self.reference_holes = {
            a.robot: ReferenceHole(
                a.robot,
                np.add(a.centre_design_w_mm, a.centre_error_mm),
                np.asarray(a.normal, float) / np.linalg.norm(a.normal),
                a.diameter_mm,
            )
            for a in config.reference_artefacts
        }
        self._type_deviation = self._stream("body-type").normal(
            0.0, config.body.type_deviation_sigma_mm, (len(self.features.features), 3)
        )

    @classmethod
    def from_file(cls, path: str | Path) -> World:
        path = Path(path)
        return cls(load_world_config(path), path.parent)

    # --- randomness -------------------------------------------------------------------------

    def _stream(self, name: str) -> np.random.Generator:
        """A generator for the named stream: the same seed and name give the same sequence."""
        key = zlib.crc32(name.encode())
        return np.random.default_rng(np.random.SeedSequence(self.config.seed, spawn_key=(key,)))

    def _rng(self, name: str) -> np.random.Generator:
        """The running generator of the named stream (created on first use)."""
        if name not in self._streams:
            self._streams[name] = self._stream(name)
        return self._streams[name]

    def _true_artefacts(self) -> ArtefactConfig:
        """The certificate with each certified coordinate off by N(0, (U/2)²) when switched on."""
        cert = self.certificate
        if not self.config.artefact_truth.enabled:
            return cert
        rng = self._stream("artefacts")

        def off(points, u_mm: float) -> list:
            P = np.asarray(points, float)
            return (P + rng.normal(0.0, u_mm / 2.0, P.shape)).tolist()

        sp, tg, fx = cert.sphere_plate, cert.target, cert.fixture
        return cert.model_copy(
            update={
                "sphere_plate": sp.model_copy(
                    update={"centers_p_mm": off(sp.centers_p_mm, sp.uncertainty_mm)}
                ),
                "target": tg.model_copy(
                    update={
                        "nests_g_mm": off(tg.nests_g_mm, tg.uncertainty_mm),
                        "spheres_g_mm": off(tg.spheres_g_mm, tg.uncertainty_mm),
                    }
                ),
                "fixture": fx.model_copy(
                    update={"fiducials_w_mm": off(fx.fiducials_w_mm, fx.uncertainty_mm)}
                ),
            }
        )

    def _small_pose(
        self, rng: np.random.Generator, sigma_mm: float, sigma_deg: float
    ) -> np.ndarray:
        return from_axis_angle(rng.normal(0, np.radians(sigma_deg), 3), rng.normal(0, sigma_mm, 3))

    # --- clock and temperature --------------------------------------------------------------

    def advance_clock(self, seconds: float) -> None:
        """Let `seconds` of cell time pass (operations advance it by their `[clock]` durations)."""
        self.clock_s += seconds

    def cell_temperature_c(self) -> float:
        """Air temperature of the cell now (°C): what a PLC temperature register would report."""
        th = self.config.thermal
        return th.cell_start_c + th.cell_rise_c_per_h * self.clock_s / 3600.0

    def arm_temperature_c(self) -> float:
        """Temperature of the robot arms now (°C): the cell plus the warm-up since shift start."""
        th = self.config.thermal
        warm = 1.0 - np.exp(-self.clock_s / 3600.0 / th.warmup_tau_h)
        return self.cell_temperature_c() + th.warmup_rise_c * float(warm)

    def body_temperature_c(self) -> float | None:
        """Temperature of the body in the fixture (°C), None without one: bodies come from a
        paint-free body shop in the same hall, so the thin sheet follows the cell air (minutes)
        and sits `body.excess_c` above it."""
        if self.body is None:
            return None
        return self.cell_temperature_c() + self.config.body.excess_c

    def body_scale(self) -> float:
        """1 + α (T_body − T_ref): how much larger the body is now than its geometry at T_ref."""
        t = self.body_temperature_c()
        if t is None:
            return 1.0
        return 1.0 + self.config.body.expansion_per_c * (t - self.config.thermal.reference_c)

    def _arm_delta_c(self) -> float:
        return self.arm_temperature_c() - self.config.thermal.reference_c

    # --- robots -----------------------------------------------------------------------------

    def robot(self, name: str) -> RobotState:
        try:
            return self.robots[name]
        except KeyError:
            raise WorldError(f"no robot {name!r} (robots: {', '.join(self.robots)})") from None

    def move_robot(self, name: str, q_ctrl_cmd_rad: np.ndarray) -> np.ndarray:
        """Move to commanded controller joints; returns the joints the encoders report (ctrl, rad).

        The robot stops at the command plus repeatability noise: a part the encoders see and
        report, and a hidden part (backlash) they do not (see `robot_at`).
        """
        r = self.robot(name)
        seen = self._rng(f"robot-{name}").normal(0, np.radians(r.config.encoder_sigma_deg), 6)
        q_reported = r.truth.joints_from_controller(np.asarray(q_ctrl_cmd_rad, float))
        return self.robot_at(name, r.truth.joints_to_controller(q_reported + seen))

    def robot_at(self, name: str, q_ctrl_reported_rad: np.ndarray) -> np.ndarray:
        """The robot came to rest where its encoders read `q_ctrl_reported_rad` (ctrl, rad).

        Adds the hidden part of the repeatability (what the encoders do not see), notes the
        direction each joint came from (backlash) and advances the clock by one move (a short
        one, `[clock] short_move_deg`, by `short_move_s`); returns
        the reported joints unchanged. The sim robot controller calls this on arrival.
        """
        r = self.robot(name)
        q = r.truth.joints_from_controller(np.asarray(q_ctrl_reported_rad, float))
        moved = q - r.q_reported_rad
        r.approach = np.where(np.abs(moved) > _FLANK_CHANGE_RAD, np.sign(moved), r.approach)
        clock = self.config.clock
        short = np.max(np.abs(moved)) < np.radians(clock.short_move_deg)
        self.advance_clock(clock.short_move_s if short else clock.move_s)
        hidden = self._rng(f"robot-hidden-{name}").normal(
            0, np.radians(r.config.hidden_sigma_deg), len(q)
        )
        r.q_reported_rad = q
        r.q_link_rad = q + hidden
        return r.truth.joints_to_controller(q)

    def H_w_f(self, name: str) -> np.ndarray:
        """True flange pose of robot `name` in W (after any `settle_base`)."""
        r = self.robot(name)
        return compose(r.H_settle, r.truth.H_w_f(r.q_link_rad, r.approach, self._arm_delta_c()))

    def settle_base(self, name: str, shift_w_mm: np.ndarray) -> None:
        """Shift robot `name`'s base by `shift_w_mm` (W) on top of any earlier shift: a settling
        foundation or a knock, a drift no calibration of the past knows."""
        r = self.robot(name)
        r.H_settle = compose(translation(tuple(np.asarray(shift_w_mm, float))), r.H_settle)

    def flange_points_w_mm(self, name: str, q_ctrl_deg: np.ndarray) -> np.ndarray:
        """True flange points in W (N, 3; mm) of robot `name` at N controller joint vectors
        (N, 6; deg), rigid links at the arm's temperature now: where it is along a move (the
        zone watch; the arm's bending and backlash, below a mm, left out)."""
        r = self.robot(name)
        q_ctrl = np.radians(np.atleast_2d(np.asarray(q_ctrl_deg, float)))
        q = r.truth.joints_from_controller(q_ctrl)
        return r.truth.flange_points_w_mm(q, self._arm_delta_c())

    def H_w_k(self, name: str) -> np.ndarray:
        """True pose in W of what is mounted on the rod's key (the rod key frame + mount error)."""
        r = self.robot(name)
        return compose(self.H_w_f(name), r.H_f_k, r.H_mount_error)

    def mount(self, name: str, tool: Tool | None) -> None:
        """Mount the sensor or the target on the rod of robot `name` (or leave it empty).

        What was on the rod comes off: a target goes back to the bench.
        """
        r = self.robot(name)
        if r.mounted == "target" and self.target_at == ("robot", name):
            self.target_at = ("bench", "")
        if tool == "sensor" and self.sensor_on_bench == name:
            self.sensor_on_bench = None
        if tool == "target":
            if self.target_at[0] == "robot" and self.target_at[1] != name:
                self.robot(self.target_at[1]).mounted = None
            self.target_at = ("robot", name)
        r.mounted = tool
        k = self.config.key
        r.H_mount_error = self._small_pose(
            self._rng("mount"), k.mount_repeatability_mm, k.mount_repeatability_deg
        )

    def H_w_s(self, name: str) -> np.ndarray:
        """True sensor pose in W: on its robot's rod, or on the calibration bench."""
        r = self.robot(name)
        if self.sensor_on_bench == name:
            return compose(self.H_w_a(name), self.config.bench.H_a_s.H)
        if r.mounted != "sensor":
            raise WorldError(f"robot {name}: the sensor is not mounted (mounted: {r.mounted})")
        return compose(self.H_w_k(name), r.H_k_s)

    def H_w_g(self) -> np.ndarray:
        """True target pose in W, wherever it is (bench, a robot's rod, the view stand)."""
        where, name = self.target_at
        if where == "robot":
            if self.robot(name).mounted != "target":
                raise WorldError(f"robot {name}: the target is not mounted")
            return compose(self.H_w_k(name), self.H_k_g)
        if where == "stand":
            assert self.H_w_g_stand is not None
            return self.H_w_g_stand
        return compose(self.H_w_a(self.arm_robot), self.config.bench.H_a_g.H)

    def put_sensor_on_bench(self, name: str) -> None:
        """Dismount robot `name`'s sensor and lay it on the calibration bench, plate in view."""
        self.robot(name).mounted = None
        self.sensor_on_bench = name
        self.arm_robot = name

    def put_target_on_bench(self) -> None:
        """Lay the target on the calibration bench (off a rod if it was mounted)."""
        where, name = self.target_at
        if where == "robot" and self.robot(name).mounted == "target":
            self.robot(name).mounted = None
        self.target_at = ("bench", "")

    def put_target_on_stand(self, name: str) -> None:
        """Fix the target in the view of robot `name`'s mounted sensor (hand-eye step)."""
        rng = self._rng("operator")
        placement = self._small_pose(rng, 1.0, 0.3)  # placed by hand, within about 1 mm
        self.H_w_g_stand = compose(self.H_w_s(name), self.config.target.H_s_g_view.H, placement)
        self.target_at = ("stand", name)

    # --- body -------------------------------------------------------------------------------

    def load_body(self, body_id: str) -> BodyInFixture:
        """A body arrives and is clamped: relocation error, its own feature deviations."""
        fx = self.config.fixture
        H_w_body = self._small_pose(
            self._rng("fixture"), fx.relocation_sigma_mm, fx.relocation_sigma_deg
        )
        body_rng = self._stream(f"body-{body_id}")
        n = len(self.features.features)
        dev = self._type_deviation + body_rng.normal(
            0, self.config.body.body_deviation_sigma_mm, (n, 3)
        )
        ddia = body_rng.normal(0, self.config.body.diameter_sigma_mm, n)
        centres, normals, dias = {}, {}, {}
        for i, f in enumerate(self.features.features):
            centres[f.id] = transform_points(H_w_body, f.nominal + dev[i])
            normals[f.id] = transform_vectors(H_w_body, np.array(f.normal))
            if f.diameter_mm is not None:
                dias[f.id] = f.diameter_mm + ddia[i]
        fixed = transform_points(H_w_body, np.array(self.config.body.fixed_point_mm))
        self.body = BodyInFixture(body_id, H_w_body, centres, normals, dias, fixed, self.body_scale)
        return self.body

    def unload_body(self) -> None:
        self.body = None

    # --- laser tracker ----------------------------------------------------------------------

    def place_smr(self, *location: str) -> None:
        """Put the SMR: ("fiducial", i), ("target_nest", j), ("flange", robot) or () to remove."""
        if location and location[0] not in ("fiducial", "target_nest", "flange"):
            raise WorldError(f"unknown SMR location {location!r}")
        self.smr_at = tuple(location) or None

    def smr_w(self) -> np.ndarray:
        """True SMR centre in W."""
        if self.smr_at is None:
            raise BeamBlocked("no SMR in the beam")
        kind, arg = self.smr_at[0], self.smr_at[1]
        if kind == "fiducial":
            fids = self.artefacts.fixture.fiducials_w_mm
            if not 0 <= int(arg) < len(fids):
                raise BeamBlocked(f"fiducial nest {arg} does not exist")
            return np.array(fids[int(arg)])
        if kind == "target_nest":
            nests = self.artefacts.target.nests_g_mm
            if not 0 <= int(arg) < len(nests):
                raise BeamBlocked(f"target nest {arg} does not exist")
            return transform_points(self.H_w_g(), np.array(nests[int(arg)]))
        return transform_points(self.H_w_f(arg), np.array(self.robot(arg).config.flange_smr_f_mm))

    def tracker_sigma_mm(self, p_t: np.ndarray) -> float:
        """1σ per axis at the SMR position (tracker frame): fraction of the MPE at that range."""
        tc = self.config.tracker
        mpe = tc.mpe_constant_mm + tc.mpe_per_metre_mm * float(np.linalg.norm(p_t)) / 1000.0
        return tc.sigma_per_mpe * mpe

    def tracker_systematic(self, p_t: np.ndarray) -> np.ndarray:
        """Where the tracker's systematic errors put a true point p (T frame, mm)."""
        ts = self.config.tracker_systematics
        if not ts.enabled:
            return p_t
        z = self._tracker_sys
        arcsec = np.radians(ts.angle_sigma_arcsec / 3600.0)
        scale = 1e-6 * (ts.scale_sigma_ppm * z[0] + 0.95 * ts.air_temperature_error_sigma_c * z[1])
        r = float(np.linalg.norm(p_t))
        az = np.arctan2(p_t[1], p_t[0])
        el = np.arcsin(p_t[2] / r)
        r = r * (1.0 + scale) + ts.range_offset_sigma_mm * z[2]
        az = az + arcsec * (z[3] * np.cos(az) + z[4] * np.sin(az))
        el = el + arcsec * z[5]
        return r * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])

    def tracker_measure(self) -> tuple[np.ndarray, np.ndarray]:
        """(SMR centre in T with noise, 1σ per axis) in mm; BeamBlocked when there is none."""
        p_t = transform_points(invert(self.H_w_t), self.smr_w())
        sigma = self.tracker_sigma_mm(p_t)
        self.advance_clock(self.config.tracker.measure_time_s)
        measured = self.tracker_systematic(p_t)
        return measured + self._rng("tracker").normal(0, sigma, 3), np.full(3, sigma)

    # --- measuring arm ----------------------------------------------------------------------

    def H_w_a(self, robot: str) -> np.ndarray:
        """True arm pose in W at its placement for `robot`."""
        for p in self.config.arm.placements:
            if p.robot == robot:
                return p.H_w_a.H
        raise WorldError(f"no arm placement for robot {robot!r}")

    def move_arm(self, robot: str) -> None:
        """Carry the arm to its placement for `robot`."""
        self.H_w_a(robot)
        self.arm_robot = robot

    def H_w_p(self) -> np.ndarray:
        """True sphere-plate pose in W: in front of the sensor on the bench."""
        if self.sensor_on_bench is None:
            raise WorldError("the sphere plate stands on the bench; no sensor is on it")
        return compose(self.H_w_s(self.sensor_on_bench), self.config.sphere_plate.H_s_p_design.H)

    def key_frame_w(self, owner: KeyOwner, robot: str) -> np.ndarray:
        """True pose in W of a key frame: the sensor's, the target's, or the rod's flange end."""
        if owner == "sensor":
            return compose(self.H_w_s(robot), invert(self.robot(robot).H_k_s))
        if owner == "target":
            return compose(self.H_w_g(), invert(self.H_k_g))
        return compose(self.H_w_f(robot), self.robot(robot).config.H_f_pin_error.H)

    def probe(self, artefact: tuple[str, ...], n: int) -> tuple[np.ndarray, float]:
        """n probe-centre points (A frame, mm, with noise) on an artefact, and the probe radius.

        artefact: ("plate_sphere", i), ("target_sphere", i), ("target_smr", j), or
        ("key", owner, surface) with owner sensor/target/rod and surface face, pin, keyway_left
        or keyway_right.
        """
        rng = self._rng("arm")
        r_probe = self.config.arm.probe_radius_mm
        kind = artefact[0]
        if kind == "plate_sphere":
            c = self.artefacts.sphere_plate.centers_p_mm[int(artefact[1])]
            H = self.H_w_p()
            P_w = _sphere_cap(
                H, np.array(c), self.artefacts.sphere_plate.radius_mm + r_probe, n, rng
            )
        elif kind in ("target_sphere", "target_smr"):
            t = self.artefacts.target
            c = (
                t.spheres_g_mm[int(artefact[1])]
                if kind == "target_sphere"
                else t.nests_g_mm[int(artefact[1])]
            )
            radius = (
                t.sphere_radius_mm
                if kind == "target_sphere"
                else self.artefacts.target.smr_radius_mm
            )
            P_w = _sphere_cap(self.H_w_g(), np.array(c), radius + r_probe, n, rng)
        elif kind == "key":
            owner, surface = artefact[1], artefact[2]
            P_k = _key_probe_points(self.config.key, surface, r_probe, n, rng)
            P_w = transform_points(self.key_frame_w(owner, self.arm_robot), P_k)
        else:
            raise WorldError(f"unknown artefact {artefact!r}")
        P_a = self._arm_sys(transform_points(invert(self.H_w_a(self.arm_robot)), P_w))
        self.advance_clock(n * self.config.clock.probe_point_s)
        return P_a + rng.normal(0, self.config.arm.sigma_mm, P_a.shape), r_probe

    # --- camera -----------------------------------------------------------------------------

    def feature_in_view(self, name: str) -> Feature | None:
        """The body feature nearest the optical axis of robot `name`'s sensor, inside the working
        range and the image, or None."""
        if self.body is None:
            return None
        r = self.robot(name)
        H_s_w = invert(self.H_w_s(name))
        best, best_off = None, np.inf
        wr = r.sensor.working_range
        for f in self.features.for_robot(name) or self.features.features:
            c = transform_points(H_s_w, self.body.centre_w(f.id))
            if not wr.min_z_mm < c[2] < wr.max_z_mm:
                continue
            off = float(np.hypot(c[0], c[1]))
            half_fov = 0.5 * r.sensor.camera.height_px / r.sensor.camera.fy_px * c[2]
            if off < half_fov and off < best_off:
                best, best_off = f, off
        return best

    def H_w_board(self, name: str) -> np.ndarray | None:
        """True pose of the calibration board on the bench in robot `name`'s reach, or None."""
        rc = self.robot(name).config
        if rc.H_w_board_design is None or self.board is None:
            return None
        error = np.eye(4) if rc.H_w_board_error is None else rc.H_w_board_error.H
        return compose(rc.H_w_board_design.H, error)

    def board_in_view(self, name: str) -> np.ndarray | None:
        """H_s_b of the bench board when its centre lies in robot `name`'s working range and
        image, else None."""
        H_w_b = self.H_w_board(name)
        if H_w_b is None or self.board is None or self.sensor_on_bench == name:
            return None
        sensor = self.robot(name).sensor
        H_s_b = compose(invert(self.H_w_s(name)), H_w_b)
        b = self.board
        half = 0.5 * b.square_mm * np.array([b.squares_x, b.squares_y, 0.0])
        c = transform_points(H_s_b, half)
        wr, cam = sensor.working_range, sensor.camera
        if not wr.min_z_mm < c[2] < wr.max_z_mm:
            return None
        u, v = cam.fx_px * c[0] / c[2] + cam.cx_px, cam.fy_px * c[1] / c[2] + cam.cy_px
        return H_s_b if 0 <= u < cam.width_px and 0 <= v < cam.height_px else None

    def render(
        self, name: str, exposure_us: float | None = None, lights: SimLights | None = None
    ) -> np.ndarray:
        """The image robot `name`'s sensor takes now at `exposure_us` (uint8, rows × columns),
        with the lights given (`laser`, `ring` on/off; None: both on)."""
        r = self.robot(name)
        rng = self._rng(f"camera-{name}")
        self.advance_clock(self.config.clock.image_s)
        laser, ring = (True, True) if lights is None else (lights.laser, lights.ring)
        H_s_b = self.board_in_view(name)
        if H_s_b is not None:
            assert self.board is not None
            truth = SensorTruth.from_model(r.sensor)
            return render_board(
                truth, self.board, H_s_b, rng, exposure_us=exposure_us, laser=laser, ring=ring
            )
        exp = {
            "exposure_us": exposure_us,
            "ring_light_scale": float(ring),
            "laser_scale": float(laser),
        }
        H_s_w = invert(self.H_w_s(name))
        if self.sensor_on_bench == name:
            sp = self.artefacts.sphere_plate
            H_s_p = compose(H_s_w, self.H_w_p())
            centres = transform_points(H_s_p, np.array(sp.centers_p_mm))
            plate = compose(H_s_p, translation((0.0, 0.0, PLATE_SURFACE_Z_MM)))
            return render_spheres(
                r.sensor,
                centres,
                sp.radius_mm,
                rng,
                H_s_plate=plate,
                **exp,
            )
        if self.target_at == ("stand", name):
            t = self.artefacts.target
            H_s_g = compose(H_s_w, self.H_w_g())
            centres = transform_points(H_s_g, np.array(t.spheres_g_mm))
            plate = compose(H_s_g, translation((0.0, 0.0, -t.sphere_radius_mm - 10.0)))
            return render_spheres(
                r.sensor,
                centres,
                t.sphere_radius_mm,
                rng,
                H_s_plate=plate,
                **exp,
            )
        reference = self.reference_hole_in_view(name)
        if reference is not None:
            H_s_h = compose(H_s_w, _frame_at(reference.centre_w_mm, reference.normal_w))
            return render_hole(r.sensor, H_s_h, reference.diameter_mm, rng, exposure_us=exposure_us)
        feature = self.feature_in_view(name)
        if feature is None:
            # Nothing in the working range: the cell floor 2 m away.
            return render_surface(
                r.sensor,
                translation((0.0, 0.0, 2000.0)) @ _facing(),
                rng,
                **exp,
            )
        assert self.body is not None
        H_s_h = compose(
            H_s_w, _frame_at(self.body.centre_w(feature.id), self.body.normals_w[feature.id])
        )
        if feature.kind == "hole":
            return render_hole(
                r.sensor,
                H_s_h,
                self.body.diameters_mm[feature.id],
                rng,
                **exp,
            )
        return render_surface(r.sensor, H_s_h, rng, **exp)

    def reference_hole_in_view(self, name: str) -> ReferenceHole | None:
        """Robot `name`'s drift-check hole when it lies near the optical axis inside the working
        range (the sensor looking at the plate), else None."""
        hole = self.reference_holes.get(name)
        if hole is None:
            return None
        r = self.robot(name)
        c = transform_points(invert(self.H_w_s(name)), hole.centre_w_mm)
        wr = r.sensor.working_range
        half_fov = 0.5 * r.sensor.camera.height_px / r.sensor.camera.fy_px * c[2]
        if wr.min_z_mm < c[2] < wr.max_z_mm and float(np.hypot(c[0], c[1])) < half_fov:
            return hole
        return None


@dataclass(frozen=True)
class _ArmField:
    """The arm's volumetric error: p ↦ p (1 + scale) + a_j sin(2π u_j · p / λ + φ_j) on axis j."""

    scale: float
    amplitudes_mm: np.ndarray  # (3,)
    directions: np.ndarray  # (3, 3) unit rows u_j
    phases: np.ndarray  # (3,)
    wavelength_mm: float

    @classmethod
    def draw(cls, cfg: ArmSystematics, rng: np.random.Generator) -> _ArmField:
        u = rng.normal(size=(3, 3))
        values = cls(
            scale=1e-6 * cfg.scale_sigma_ppm * rng.normal(),
            amplitudes_mm=cfg.field_sigma_mm * rng.normal(size=3),
            directions=u / np.linalg.norm(u, axis=1)[:, None],
            phases=rng.uniform(0, 2 * np.pi, 3),
            wavelength_mm=cfg.field_wavelength_mm,
        )
        if cfg.enabled:
            return values
        return cls(0.0, np.zeros(3), values.directions, values.phases, cfg.field_wavelength_mm)

    def __call__(self, P_a: np.ndarray) -> np.ndarray:
        arg = 2 * np.pi * (P_a @ self.directions.T) / self.wavelength_mm + self.phases
        return P_a * (1.0 + self.scale) + self.amplitudes_mm * np.sin(arg)


def true_sensor(nominal: SensorModel, unit: SensorUnitTruth | None) -> SensorModel:
    """The sensor as it is: the nominal file with the unit's true camera and laser planes."""
    if unit is None:
        return nominal
    d = nominal.model_dump()
    u = unit.model_dump()
    lasers = u.pop("lasers")
    d["camera"].update(u)
    names = [p["name"] for p in d["lasers"]]
    if sorted(names) != sorted(p["name"] for p in lasers):
        got = [p["name"] for p in lasers]
        raise WorldError(f"sensor_truth.lasers: expected planes {names}, got {got}")
    d["lasers"] = lasers
    return SensorModel.model_validate(d)


def _facing() -> np.ndarray:
    """A plane frame whose +z points back at the camera (rotation by π about x)."""
    return from_axis_angle([np.pi, 0.0, 0.0])


def _frame_at(p_w: np.ndarray, n_w: np.ndarray) -> np.ndarray:
    """A frame at p with +z along n (rotation about n arbitrary)."""
    u, v = plane_basis(n_w)
    return make_transform(np.column_stack([u, v, n_w / np.linalg.norm(n_w)]), p_w)


def _sphere_cap(
    H_w_x: np.ndarray,
    c_x: np.ndarray,
    radius: float,
    n: int,
    rng: np.random.Generator,
    cap_deg: float = 70.0,
) -> np.ndarray:
    """n points (W) on a sphere about c (frame x), within cap_deg of the frame's +z."""
    pts = []
    while len(pts) < n:
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        if d[2] > np.cos(np.radians(cap_deg)):
            pts.append(c_x + radius * d)
    return transform_points(H_w_x, np.array(pts))


def _key_probe_points(
    key: KeyGeometry, surface: str, r_probe: float, n: int, rng: np.random.Generator
) -> np.ndarray:
    """Probe-centre points (K frame) touching one surface of the key interface."""
    if surface == "face":
        pts = []
        while len(pts) < n:
            x, y = rng.uniform(-key.face_radius_mm, key.face_radius_mm, 2)
            rho = np.hypot(x, y)
            in_keyway = (
                key.keyway_start_mm - 1 < x < key.keyway_end_mm + 1
                and abs(y) < key.keyway_width_mm / 2 + 1
            )
            if key.pin_hole_radius_mm + 1.0 < rho < key.face_radius_mm - 1.0 and not in_keyway:
                pts.append((x, y, r_probe))
        return np.array(pts, float)
    if surface == "pin":
        a = rng.uniform(0, 2 * np.pi, n)
        z = -rng.uniform(1.0, key.pin_hole_depth_mm - 1.0, n)
        rho = key.pin_hole_radius_mm - r_probe
        if rho <= 0:
            raise WorldError("the probe ball does not fit in the pin hole")
        return np.column_stack([rho * np.cos(a), rho * np.sin(a), z])
    if surface in ("keyway_left", "keyway_right"):
        half = key.keyway_width_mm / 2 - r_probe
        if half <= 0:
            raise WorldError("the probe ball does not fit in the keyway")
        x = rng.uniform(key.keyway_start_mm + r_probe, key.keyway_end_mm - r_probe, n)
        z = -rng.uniform(0.5, key.keyway_depth_mm - 0.5, n)
        # looking down the slot from the pin hole (x ahead, z up), the left wall is at +y
        side = 1.0 if surface == "keyway_left" else -1.0
        return np.column_stack([x, np.full(n, side * half), z])
    raise WorldError(f"unknown key surface {surface!r} (face, pin, keyway_left, keyway_right)")
