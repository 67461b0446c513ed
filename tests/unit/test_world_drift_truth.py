"""The world's truth for the drift check and results at 20 °C: the body grows with its
temperature about the fixed point, the reference holes are where the sensor sees them, a base
settles when told."""

from pathlib import Path

import numpy as np
import pytest

from sim_devices.cell import load_programs
from sim_devices.world import World

CONFIG = Path(__file__).resolve().parents[2] / "config"
WORLD = CONFIG / "sim" / "world.toml"


@pytest.fixture(scope="module")
def world() -> World:
    return World.from_file(WORLD)


def test_the_body_grows_with_the_cell_temperature_about_its_fixed_point(world):
    world.clock_s = 0.0
    body = world.load_body("WVWZZZ1KZAW000001")
    at_20 = body.centre_w(7).copy()
    assert world.body_temperature_c() == pytest.approx(world.cell_temperature_c())
    assert np.allclose(at_20, body.centres_ref_w_mm[7])  # 20 °C at the shift start
    world.advance_clock(8 * 3600.0)  # +2 K
    t = world.body_temperature_c()
    assert t == pytest.approx(22.0)
    c = body.fixed_point_w_mm
    grown = body.centre_w(7)
    assert np.allclose(grown - c, (at_20 - c) * (1 + 11.5e-6 * 2.0))
    assert 0.05 < np.linalg.norm(grown - at_20) < 0.2  # feature 7 is metres from the pin
    world.unload_body()
    assert world.body_temperature_c() is None


def test_each_robot_sees_its_reference_hole_at_posture_900(world):
    programs = load_programs(CONFIG / "sim" / "programs.toml")
    for name in world.robots:
        world.robot_at(name, np.radians(programs[name][900]))  # controller joints
        hole = world.reference_hole_in_view(name)
        assert hole is not None
        assert hole.robot == name
        image = world.render(name)
        assert image.max() > 0


def test_a_settled_base_moves_the_sensor(world):
    before = world.H_w_s("r1")[:3, 3].copy()
    world.settle_base("r1", np.array([0.0, 0.0, -0.1]))
    assert np.allclose(world.H_w_s("r1")[:3, 3] - before, [0.0, 0.0, -0.1])
    world.settle_base("r1", np.array([0.0, 0.0, 0.1]))
    assert np.allclose(world.H_w_s("r1")[:3, 3], before)
