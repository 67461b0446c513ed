"""Offline programming of the cell: one measuring posture per feature, from IK, and the
calibration postures of methods 2 and 2c.

What an integrator does off line: from the layout drawing (nominal base poses, nominal rod and
sensor mounting), the nominal robot model and the CAD features, place the sensor so that the
feature sits on the laser cross at the standoff, looking along −normal, and solve IK on the
*nominal* model. The roll about the optical axis is free: the one whose solution stays farthest
from the joint limits wins. The result is data (`config/sim/programs.toml`) that the simulated
robot controllers load as their taught programs; an unreachable feature is an error naming it.

It reads the world file only for the layout drawing (`station.tools.cell_layout`: the
`*_design` poses, the calibration joints, the nominal model, sensor, feature, artefact and board
files) and never a truth value; it lives on the station side because it runs the station's IK,
campaign planning and sensor-view planning, which the simulator must never import.

Calibration postures (table `calibration_postures`; the station's
`config/calibration_postures.toml` says which numbers serve which step):
- 1000: the calibration posture (sensor facing the sphere plate / the target stand);
- 1001-1010: joint 1 alone from −45° to 45°, the other joints at posture 1000 (base frame);
- 1101-1110: joint 2 alone from −20° to 40°, the other joints at posture 1000 (base frame);
- 900: the drift check (table `reference_postures`): the robot's reference hole plate;
- 2001-2100: the method-2c campaign: 100 poses chosen D-optimally (`plan_campaign`, nominal
  model) within ±30° per joint of the robot's measuring postures, for an SMR in nest N4 of the
  target mounted on the rod (position from the drawings);
- 3001-3015: the sensor-calibration views over the robot's bench board, one per view of
  `plan_views` (station/sensorcal/planning.py), from the board's set-up drawing and the nominal
  rod and sensor mounting (robots without a bench board have none).

Approach postures (table `approach_postures`, `station.approach`): for every posture N above, a
via posture `approach_posture(N)` = N + 30000 at the controller joints of N minus
APPROACH_DELTA_DEG on every joint, so that the station's "via N + 30000, then N" brings each
joint into N moving in the + direction of the controller, whichever posture came before. An
approach outside the nominal model's joint limits is an error naming the posture.

    python -m station.tools.offline_programming --world config/sim/world.toml \
        --out config/sim/programs.toml
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import cast

import numpy as np

from station.approach import APPROACH_DELTA_DEG, approach_posture
from station.calibration.artefact_config import load_artefacts
from station.calibration.campaign import plan_campaign
from station.features import Feature, load_features
from station.geometry import compose, invert, make_transform, plane_basis, rot_z, transform_points
from station.kinematics.errors import IKError
from station.kinematics.ik import ik
from station.kinematics.kinematics import RobotKinematics
from station.kinematics.robot_model import load_robot_model
from station.sensorcal.board import CharucoSection, load_board
from station.sensorcal.planning import plan_views
from station.toml_out import toml_document
from station.tools.cell_layout import CellLayout, RobotLayout, load_cell_layout
from station.vision.sensor import load_sensor_model

ROLLS_DEG = tuple(range(-180, 180, 30))
# Comfortable start: arm raised forward, wrist bent down toward the body.
SEED_DEG = (0.0, 20.0, -10.0, 0.0, -60.0, 0.0)

CALIBRATION_POSTURE = 1000
REFERENCE_POSTURE = 900  # the drift check: the robot's hole plate (world `reference_artefacts`)
JOINT1_SWEEP = (1001, np.linspace(-45.0, 45.0, 10))  # first posture number, joint 1 (deg)
JOINT2_SWEEP = (1101, np.linspace(-20.0, 40.0, 10))  # first posture number, joint 2 (deg)
CAMPAIGN_FIRST, CAMPAIGN_POSES, CAMPAIGN_SPREAD_DEG, CAMPAIGN_SEED = 2001, 100, 30.0, 0
CAMPAIGN_NEST = 3  # N4
SENSOR_VIEWS_FIRST = 3001
TARGET_G_IN_KEY_MM = (0.0, 0.0, 62.0)  # the target drawing: target frame in its key frame


class PostureError(ValueError):
    """A feature no measuring posture reaches; the message names it."""


def sensor_pose_for(feature: Feature, p_s_cross_mm: np.ndarray, roll_rad: float) -> np.ndarray:
    """H_w_s that puts the feature at p_s_cross (S) with the optical axis along −normal."""
    n = np.array(feature.normal)
    z = -n
    u, _ = plane_basis(z)
    x = u
    R = make_transform(np.column_stack([x, np.cross(z, x), z]), (0, 0, 0))
    R = R @ make_transform(rot_z(roll_rad), (0, 0, 0))
    # p_w = R · p_s + t with p_w = feature centre at p_s = p_s_cross
    t = feature.nominal - R[:3, :3] @ p_s_cross_mm
    return make_transform(R[:3, :3], t)


def program_for(robot: RobotLayout, features: list[Feature], base: Path) -> list[dict[str, object]]:
    """Posture table of one robot: controller joint angles (deg) per posture number."""
    model = load_robot_model(base / robot.model_file)
    kin = RobotKinematics(model)
    sensor = load_sensor_model(base / robot.sensor_file)
    p_cross, _ = sensor.laser_axis
    H_w_b = robot.H_w_b_design.H
    H_f_s = compose(robot.H_f_k_design.H, robot.H_k_s_design.H)
    seed = np.radians(SEED_DEG)
    rows = []
    for f in features:
        best: tuple[float, np.ndarray, float] | None = None
        errors = []
        for roll in ROLLS_DEG:
            H_b_f = compose(
                invert(H_w_b), sensor_pose_for(f, p_cross, np.radians(roll)), invert(H_f_s)
            )
            try:
                sol = ik(kin, H_b_f, seed, tool=np.eye(4))
            except IKError as exc:
                errors.append(f"roll {roll}°: {exc}")
                continue
            span = model.q_max_rad - model.q_min_rad
            margin = float(
                np.min(np.minimum(sol.q_rad - model.q_min_rad, model.q_max_rad - sol.q_rad) / span)
            )
            if best is None or margin > best[0]:
                best = (margin, sol.q_rad, roll)
        if best is None:
            raise PostureError(
                f"feature {f.name} (id {f.id}) of robot {robot.name}: no measuring posture "
                f"reaches it ({errors[0] if errors else 'no roll tried'})"
            )
        q_ctrl_deg = np.degrees(model.joints_to_controller(best[1]))
        rows.append(
            {
                "robot": robot.name,
                "posture": f.posture,
                "feature": f.name,
                "roll_deg": float(best[2]),
                "joints_deg": [round(float(v), 6) for v in q_ctrl_deg],
            }
        )
    return rows


def make_programs(world: CellLayout, base: Path) -> list[dict[str, object]]:
    features = load_features(base / world.features_file)
    rows = []
    for robot in world.robots:
        rows += program_for(robot, features.for_robot(robot.name), base)
    return rows


def make_reference_programs(world: CellLayout, base: Path) -> list[dict[str, object]]:
    """Per robot the drift-check posture (REFERENCE_POSTURE): its hole plate on the laser cross
    at the standoff, from the plate's drawing position (never its as-built one)."""
    rows = []
    robots = {r.name: r for r in world.robots}
    for a in world.reference_artefacts:
        hole = Feature(
            id=REFERENCE_POSTURE,
            name=f"REF-{a.robot}",
            kind="hole",
            nominal_mm=a.centre_design_w_mm,
            normal=a.normal,
            diameter_mm=a.diameter_mm,
            tolerance_mm=1.0,
            normal_tolerance_mm=1.0,
            robot=a.robot,
            posture=REFERENCE_POSTURE,
        )
        rows += program_for(robots[a.robot], [hole], base)
    return rows


def _row(robot: str, posture: int, purpose: str, q_ctrl_deg: np.ndarray) -> dict[str, object]:
    return {
        "robot": robot,
        "posture": posture,
        "purpose": purpose,
        "joints_deg": [round(float(v), 6) for v in q_ctrl_deg],
    }


def calibration_program_for(
    robot: RobotLayout,
    measuring: list[dict[str, object]],
    nest_g_mm: np.ndarray,
    base: Path,
    board: CharucoSection | None = None,
) -> list[dict[str, object]]:
    """Calibration postures of one robot (see the module docstring), controller joints (deg)."""
    model = load_robot_model(base / robot.model_file)
    home = np.array(robot.calibration_joints_deg, dtype=float)
    rows = [_row(robot.name, CALIBRATION_POSTURE, "calibration", home)]
    for joint, (first, angles) in ((0, JOINT1_SWEEP), (1, JOINT2_SWEEP)):
        for k, a in enumerate(angles):
            q = home.copy()
            q[joint] = a
            rows.append(_row(robot.name, first + k, f"joint{joint + 1}_sweep", q))
    q_measuring = np.radians([cast(list[float], m["joints_deg"]) for m in measuring])
    H_f_g = compose(robot.H_f_k_design.H, make_transform(np.eye(3), TARGET_G_IN_KEY_MM))
    plan = plan_campaign(
        model,
        CAMPAIGN_POSES,
        transform_points(H_f_g, nest_g_mm),
        seed=CAMPAIGN_SEED,
        around_q_rad=model.joints_from_controller(q_measuring),
        spread_rad=np.radians(CAMPAIGN_SPREAD_DEG),
    )
    for k, q in enumerate(np.degrees(plan.q_ctrl_rad)):
        rows.append(_row(robot.name, CAMPAIGN_FIRST + k, "campaign", q))
    return rows + sensor_view_program_for(robot, board, base)


def sensor_view_program_for(
    robot: RobotLayout, board: CharucoSection | None, base: Path
) -> list[dict[str, object]]:
    """The sensor-calibration views of one robot: H_w_s = board drawing · planned H_b_s, the
    flange by the nominal rod and sensor mounting, IK on the nominal model (controller, deg)."""
    if robot.H_w_board_design is None or board is None:
        return []
    model = load_robot_model(base / robot.model_file)
    H_f_s = compose(robot.H_f_k_design.H, robot.H_k_s_design.H)
    H_b_w = invert(robot.H_w_b_design.H)
    q = model.joints_from_controller(np.radians(robot.calibration_joints_deg))
    rows = []
    for k, view in enumerate(plan_views(load_sensor_model(base / robot.sensor_file), board)):
        H_b_f = compose(H_b_w, robot.H_w_board_design.H, view.H_b_s, invert(H_f_s))
        try:
            q = ik(model, H_b_f, q, tool=np.eye(4)).q_rad
        except IKError as exc:
            raise PostureError(f"{robot.name}: sensor view {view.name}: {exc}") from None
        q_ctrl = np.degrees(model.joints_to_controller(q))
        rows.append(_row(robot.name, SENSOR_VIEWS_FIRST + k, f"sensor_{view.name}", q_ctrl))
    return rows


def make_calibration_programs(
    world: CellLayout, base: Path, measuring: list[dict[str, object]]
) -> list[dict[str, object]]:
    """Calibration postures of every robot, given the measuring postures (`make_programs`)."""
    nest = np.array(load_artefacts(base / world.artefacts_file).target.nests_g_mm[CAMPAIGN_NEST])
    board = None if world.boards_file is None else load_board(base / world.boards_file)
    rows = []
    for robot in world.robots:
        mine = [m for m in measuring if m["robot"] == robot.name]
        rows += calibration_program_for(robot, mine, nest, base, board)
    return rows


def approach_program_for(
    robot: RobotLayout, rows: list[dict[str, object]], base: Path
) -> list[dict[str, object]]:
    """The approach posture of each of `rows` (one robot's postures): controller joints (deg)
    minus APPROACH_DELTA_DEG, inside the nominal model's joint limits."""
    model = load_robot_model(base / robot.model_file)
    out = []
    for row in rows:
        posture = cast(int, row["posture"])
        q_ctrl = np.asarray(cast(list[float], row["joints_deg"])) - APPROACH_DELTA_DEG
        q = model.joints_from_controller(np.radians(q_ctrl))
        if np.any(q < model.q_min_rad) or np.any(q > model.q_max_rad):
            raise PostureError(
                f"{robot.name}: posture {posture}: its approach ({APPROACH_DELTA_DEG}° below on "
                "every joint) leaves the joint limits"
            )
        out.append(
            {
                "robot": robot.name,
                "posture": approach_posture(posture),
                "approaches": posture,
                "joints_deg": [round(float(v), 6) for v in q_ctrl],
            }
        )
    return out


def make_approach_programs(
    layout: CellLayout, base: Path, taught: list[dict[str, object]]
) -> list[dict[str, object]]:
    """Approach postures of every taught posture in `taught` (any table's rows), by robot."""
    rows = []
    for robot in layout.robots:
        mine = [t for t in taught if t["robot"] == robot.name]
        rows += approach_program_for(
            robot, sorted(mine, key=lambda t: cast(int, t["posture"])), base
        )
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m station.tools.offline_programming")
    parser.add_argument("--world", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    world = load_cell_layout(args.world)
    rows = make_programs(world, args.world.parent)
    calibration = make_calibration_programs(world, args.world.parent, rows)
    header = (
        "Robot programs of the simulated cell: controller joint angles (deg) per posture\n"
        "(measuring postures, then calibration postures: see "
        "station/tools/offline_programming.py).\n"
        "Generated by `python -m station.tools.offline_programming --world config/sim/world.toml "
        "--out config/sim/programs.toml`\n"
        "from the nominal model, the layout drawing and the CAD features (never from the truth)."
    )
    reference = make_reference_programs(world, args.world.parent)
    approach = make_approach_programs(world, args.world.parent, rows + calibration + reference)
    tables = [
        ("postures", rows),
        ("calibration_postures", calibration),
        ("reference_postures", reference),
        ("approach_postures", approach),
    ]
    args.out.write_text(toml_document(header, {"schema_version": 1}, tables))
    print(
        f"wrote {args.out}: {len(rows)} measuring, {len(calibration)} calibration, "
        f"{len(reference)} drift-check and {len(approach)} approach postures"
    )


if __name__ == "__main__":
    main()
