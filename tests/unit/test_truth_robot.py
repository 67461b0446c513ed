"""The sim's true robot: its own drawing data and kinematics, agreeing with the station's code
where the two describe the same thing (the manufacturer's drawing), never sharing it."""

import ast
from pathlib import Path

import numpy as np
import pytest

from sim_devices.truth_robot import TruthRobot
from sim_devices.world_config import load_world_config
from station.kinematics import fk_batch
from station.kinematics.robot_model import load_robot_model

ROOT = Path(__file__).resolve().parents[2]
WORLDS = ("world.toml", "world_b.toml", "world_ideal.toml")


@pytest.mark.parametrize("world_file", WORLDS)
def test_the_drawing_without_errors_is_the_station_nominal_model(world_file):
    """Two codes (sim_devices/truth_robot.py, station.kinematics), two files (the world's
    [robot_build], config/robots/up50n.toml): the same drawing, so the same flange."""
    cfg = load_world_config(ROOT / "config" / "sim" / world_file)
    rc = cfg.robots[0]
    off = {"enabled": False}
    ideal = cfg.model_copy(
        update={
            "robot_terms": cfg.robot_terms.model_copy(update={"geometric_link_errors": False}),
            "thermal": cfg.thermal.model_copy(update=off),
            "transmission_error": cfg.transmission_error.model_copy(update=off),
        }
    )
    truth = TruthRobot.from_config(rc, cfg.robot_build, ideal, np.random.default_rng(0))
    nominal = load_robot_model(ROOT / "config" / "sim" / rc.model_file)
    q_ctrl = np.random.default_rng(1).uniform(-1.5, 1.5, (20, 6))
    np.testing.assert_allclose(
        truth.joints_from_controller(q_ctrl), nominal.joints_from_controller(q_ctrl), atol=1e-15
    )
    q = truth.joints_from_controller(q_ctrl)
    expected = fk_batch(nominal, q)
    for qi, H in zip(q, expected, strict=True):
        got = truth.frames(qi - truth.zero_offsets_rad)[-1]
        np.testing.assert_allclose(got, H, atol=1e-9)
        np.testing.assert_allclose(truth.joints_to_controller(qi), qi, atol=1e-15)


@pytest.mark.parametrize("module", ["truth_robot.py", "world.py", "world_config.py"])
def test_the_world_never_imports_the_estimators_kinematics(module):
    tree = ast.parse((ROOT / "sim_devices" / module).read_text())
    imported = [
        node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module
    ] + [a.name for node in ast.walk(tree) if isinstance(node, ast.Import) for a in node.names]
    assert not [m for m in imported if m.startswith("station.kinematics")]
