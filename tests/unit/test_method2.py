"""Method 2 measurement p_w = H_w_b·FK(q)·H_f_s·p_s, its stored form, and methods 2 / 2c on the
simulated cell (instrument reads from the world; its truth only scores the result)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sim_devices.world import World
from station.calibration.artefacts import key_frame, probed_sphere
from station.calibration.base_frame import base_frame_from_rows
from station.calibration.campaign import plan_campaign
from station.calibration.errors import CalibrationError
from station.calibration.handeye import (
    handeye_identified_flange,
    handeye_target_chain,
    target_in_sensor,
)
from station.calibration.method1 import target_in_arm
from station.calibration.method2 import Method2Calibration
from station.calibration.tracker_frames import body_frame, target_frame
from station.config import read_toml
from station.geometry import from_axis_angle, invert, transform_points
from station.kinematics import (
    RobotKinematics,
    RobotModel,
    fk_batch,
    identify,
    load_robot_model,
)

ROOT = Path(__file__).resolve().parents[2]
UP50N = ROOT / "config" / "robots" / "up50n.toml"
ROBOT = "r1"


@pytest.fixture(scope="module")
def nominal() -> RobotModel:
    return load_robot_model(UP50N)


def calibration(model: RobotModel, kind: str = "nominal") -> Method2Calibration:
    return Method2Calibration(
        robot=ROBOT,
        H_w_b=from_axis_angle([0.0, 0.0, np.pi / 2], [900.0, -1800.0, 250.0]),
        H_f_s=from_axis_angle([0.0, 0.0, np.pi / 2], [0.0, -58.0, 146.0]),
        model=model,
        model_kind=kind,
    )


def test_measure_is_the_paper_chain_with_the_controller_convention(nominal: RobotModel) -> None:
    model = nominal.replace(
        controller_sign=np.r_[nominal.controller_sign[:2], -1.0, nominal.controller_sign[3:]],
        controller_offset_rad=np.r_[0.0, np.radians(2.0), 0.0, 0.0, 0.0, 0.0],
    )
    cal = calibration(model)
    q_ctrl = np.radians([10.0, -30.0, -40.0, 20.0, -50.0, 70.0])
    p_s = np.array([[1.0, 2.0, 205.0], [-3.0, 0.5, 190.0]])
    H_b_f = RobotKinematics(model).fk(model.joints_from_controller(q_ctrl))
    expected = transform_points(cal.H_w_b @ H_b_f @ cal.H_f_s, p_s)
    assert np.allclose(cal.measure(q_ctrl, p_s), expected, atol=1e-9)
    assert np.allclose(cal.H_w_s(np.stack([q_ctrl, q_ctrl]))[1], cal.H_w_s(q_ctrl))
    with pytest.raises(CalibrationError, match="expected 6 finite joint angles"):
        cal.H_w_s(q_ctrl[:5])


def test_round_trip_through_json_keeps_an_identified_model(nominal: RobotModel) -> None:
    identified = nominal.replace(
        a_mm=nominal.a_mm + [0.3, -0.2, 0.1, 0.0, 0.0, 0.0],
        beta_rad=np.r_[0.0, np.radians(0.01), 0.0, 0.0, 0.0, 0.0],
    )
    cal = Method2Calibration(
        **{
            **calibration(identified).__dict__,
            "model_kind": "identified",
            "info": {"campaign_poses": 60},
        }
    )
    back = Method2Calibration.from_dict(json.loads(json.dumps(cal.to_dict())))
    q = np.radians([5.0, -20.0, -30.0, 10.0, -40.0, 15.0])
    assert np.allclose(back.H_w_s(q), cal.H_w_s(q), atol=1e-9)
    assert back.model_kind == "identified"
    assert back.info == {"campaign_poses": 60}
    assert np.allclose(back.model.beta_rad, identified.beta_rad)
    assert back.covariance is None  # an old record
    assert "covariance" not in cal.to_dict()
    block = {"schema": 1, "parameters": ["U.a_mm"], "matrix": [[1e-4]], "model_error_mm": 0.02}
    with_cov = Method2Calibration(**{**cal.__dict__, "covariance": block})
    assert Method2Calibration.from_dict(json.loads(json.dumps(with_cov.to_dict()))).covariance == (
        block
    )


def test_bad_stored_calibration_names_the_key(nominal: RobotModel) -> None:
    d = calibration(nominal).to_dict()
    for key in ("H_f_s", "model"):
        broken = {k: v for k, v in d.items() if k != key}
        with pytest.raises(CalibrationError, match=f"missing key '{key}'"):
            Method2Calibration.from_dict(broken)
    with pytest.raises(CalibrationError, match="model_kind must be one of"):
        Method2Calibration.from_dict({**d, "model_kind": "guessed"})
    with pytest.raises(CalibrationError, match="H_w_b"):
        Method2Calibration.from_dict({**d, "H_w_b": np.eye(3).tolist()})
    with pytest.raises(CalibrationError, match="model:"):
        Method2Calibration.from_dict({**d, "model": {"robot": {}}})


# --- the simulated cell ---------------------------------------------------------------------


def shoot(world: World, *location: str) -> np.ndarray:
    world.place_smr(*location)
    return world.tracker_measure()[0]


def sensor_sees_target(world: World, rng: np.random.Generator) -> np.ndarray:
    """H_s_g from the target's sphere centres in S with 0.01 mm sensor noise (no image)."""
    spheres = {f"S{i + 1}": np.array(c) for i, c in enumerate(world.artefacts.target.spheres_g_mm)}
    H_s_g = invert(world.H_w_s(ROBOT)) @ world.H_w_g()
    seen = {n: transform_points(H_s_g, c) + rng.normal(0, 0.01, 3) for n, c in spheres.items()}
    return target_in_sensor(spheres, seen, 0.08).H


def program() -> list[dict]:
    return [
        r for r in read_toml(ROOT / "config/sim/programs.toml")["postures"] if r["robot"] == ROBOT
    ]


def feature_errors(world: World, cal: Method2Calibration) -> np.ndarray:
    feats = {f.name: f.nominal for f in world.features.features}
    errors = []
    for row in program():
        q = world.move_robot(ROBOT, np.radians(row["joints_deg"]))
        p_w = feats[row["feature"]]
        p_s = transform_points(invert(world.H_w_s(ROBOT)), p_w)
        errors.append(np.linalg.norm(cal.measure(q, p_s) - p_w))
    return np.array(errors)


@pytest.fixture(scope="module")
def cell() -> tuple[World, np.ndarray]:
    world = World.from_file(ROOT / "config" / "sim" / "world.toml")
    fids = world.artefacts.fixture.fiducials()
    meas = {n: shoot(world, "fiducial", str(i)) for i, n in enumerate(fids)}
    return world, body_frame(fids, meas, 0.08).H


def test_method2_on_the_simulated_cell(cell, nominal: RobotModel) -> None:
    world, H_w_t = cell
    rng = np.random.default_rng(0)
    start = np.radians(world.robots[ROBOT].config.calibration_joints_deg)
    Q, P = [], []
    for joint, angles in ((0, np.linspace(-45, 45, 10)), (1, np.linspace(-20, 40, 10))):
        for a in angles:
            q = start.copy()
            q[joint] = np.radians(a)
            Q.append(world.move_robot(ROBOT, q))
            P.append(shoot(world, "flange", ROBOT))
    H_w_b = H_w_t @ base_frame_from_rows(nominal, np.array(Q), np.array(P)).H_t_b
    world.move_robot(ROBOT, start)
    world.put_target_on_stand(ROBOT)
    H_s_g = sensor_sees_target(world, rng)
    world.move_arm(ROBOT)
    t = world.artefacts.target
    nests = {
        n: probed_sphere(*world.probe(("target_smr", j), 12), t.smr_radius_mm).centre_mm
        for j, n in enumerate(t.nests())
    }
    surf = {
        s: world.probe(("key", "rod", s), 15)[0]
        for s in ("face", "pin", "keyway_left", "keyway_right")
    }
    H_a_f = key_frame(*surf.values(), world.config.arm.probe_radius_mm).H_a_k
    H_f_s = handeye_target_chain(H_a_f, target_in_arm(t.nests(), nests, 0.08).H, H_s_g)
    errors = feature_errors(world, Method2Calibration(ROBOT, H_w_b, H_f_s, nominal, "nominal"))
    # the nominal DH table against the sim's true link errors (≤ 1 mm, ≤ 0.05° on every link):
    # millimetres, as the paper's ±0.8 mm but larger (measured 3.0 mm max, 2.3 mm RMS)
    assert 1.0 < errors.max() < 4.0


def test_method2c_on_the_simulated_cell(cell, nominal: RobotModel) -> None:
    world, H_w_t = cell
    rng = np.random.default_rng(1)
    postures = np.radians([r["joints_deg"] for r in program()])
    # campaign: SMR in nest N4 of the target mounted on the rod (≈ 200 mm out), local poses
    smr_guess = tuple(np.array([0.0, 0.0, 162.0]) + world.artefacts.target.nests_g_mm[3])
    plan = plan_campaign(
        nominal,
        100,
        smr_guess,
        seed=0,
        around_q_rad=nominal.joints_from_controller(postures),
        spread_rad=np.radians(30.0),
    )
    world.mount(ROBOT, "target")
    world.place_smr("target_nest", "3")
    Q, P = [], []
    for q in plan.q_ctrl_rad:
        Q.append(world.move_robot(ROBOT, q))
        P.append(world.tracker_measure()[0])
    world.mount(ROBOT, "sensor")
    ident = identify(
        nominal, nominal.joints_from_controller(np.array(Q)), np.array(P), smr_guess_mm=smr_guess
    )
    H_b_f, H_t_s = [], []
    for q_cmd in postures[[0, 8, 16]]:  # target stand in the empty fixture at 3 postures
        q = world.move_robot(ROBOT, q_cmd)
        world.put_target_on_stand(ROBOT)
        H_s_g = sensor_sees_target(world, rng)
        nests = {
            n: shoot(world, "target_nest", str(j))
            for j, n in enumerate(world.artefacts.target.nests())
        }
        H_t_g = target_frame(world.artefacts.target.nests(), nests, 0.08).H
        H_t_s.append(H_t_g @ invert(H_s_g))
        H_b_f.append(fk_batch(ident.model, ident.model.joints_from_controller(q)[None])[0])
    p_cross, _ = world.robots[ROBOT].sensor.laser_axis
    H_f_s, _ = handeye_identified_flange(ident.H_t_b, H_b_f, H_t_s, about_x_mm=p_cross)
    cal = Method2Calibration(ROBOT, H_w_t @ ident.H_t_b, H_f_s, ident.model, "identified")
    errors = feature_errors(world, cal)
    # measured 0.12 mm max, 0.07 mm RMS (goal ≤ 0.2 mm max); gravity compliance, which no
    # kinematic model holds, dominates what is left
    assert errors.max() < 0.2
    assert np.sqrt(np.mean(errors**2)) < 0.12
