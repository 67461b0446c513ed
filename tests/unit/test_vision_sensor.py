"""Sensor model config and camera geometry (frame S, mm)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from station.config import ConfigError
from station.vision.camera import intersect_rays_plane, pixels_to_rays, project_points
from station.vision.sensor import load_sensor_model

SENSOR_TOML = Path(__file__).resolve().parents[2] / "config" / "sensors" / "line_cross_v1.toml"


@pytest.fixture(scope="module")
def sensor():
    return load_sensor_model(SENSOR_TOML)


def _write_variant(tmp_path: Path, old: str, new: str) -> Path:
    text = SENSOR_TOML.read_text()
    assert old in text
    path = tmp_path / "sensor.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def test_model_geometry(sensor):
    assert sensor.image_shape == (1024, 1280)
    np.testing.assert_allclose(np.linalg.norm(sensor.plane_normals, axis=1), 1.0, atol=1e-12)
    origin = np.array(sensor.laser_sheet.origin_mm)
    np.testing.assert_allclose(sensor.plane_normals @ origin, sensor.plane_offsets_mm, atol=0.5)
    point, direction = sensor.laser_axis
    assert point[2] == pytest.approx(sensor.working_range.standoff_mm)
    np.testing.assert_allclose(sensor.plane_normals @ point, sensor.plane_offsets_mm, atol=1e-9)
    # Triangulation angle between each sheet and the optical axis, ~29° by design.
    angles = np.degrees(np.arcsin(np.abs(sensor.plane_normals[:, 2])))
    assert np.all((angles > 25) & (angles < 35))
    assert direction[2] > 0


def test_rays_round_trip(sensor):
    rng = np.random.default_rng(0)
    uv = rng.uniform((0, 0), (1279, 1023), size=(200, 2))
    rays = pixels_to_rays(sensor, uv)
    np.testing.assert_allclose(rays[:, 2], 1.0)
    back = project_points(sensor, rays * rng.uniform(150, 300, size=(200, 1)))
    np.testing.assert_allclose(back, uv, atol=1e-6)


def test_ray_plane_intersection(sensor):
    rays = pixels_to_rays(sensor, np.array([[640.0, 512.0], [10.0, 1000.0]]))
    n = np.array([0.0, 0.0, -1.0])
    P, valid = intersect_rays_plane(rays, n, -200.0)
    assert valid.all()
    np.testing.assert_allclose(P[:, 2], 200.0)
    _, valid = intersect_rays_plane(rays, n, 200.0)  # plane behind the camera
    assert not valid.any()


def test_project_behind_camera_is_an_error(sensor):
    with pytest.raises(ValueError, match="in front of the camera"):
        project_points(sensor, np.array([[0.0, 0.0, -5.0]]))


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            "normal = [-0.006294, 0.877098, 0.48027]",
            "normal = [0.0, 2.0, 0.0]",
            "lasers[0].normal: expected a unit vector",
        ),
        ("fx_px = 3018.9", "fx_px = -1.0", "camera.fx_px"),
        ("origin_mm = [110.0, 110.0, 0.0]", "origin_mm = [110.0, 90.0, 0.0]", "origin_mm lies"),
        ("offset_mm = 95.7884", "offset_mm = 1.0", "no triangulation baseline"),
        ("min_z_mm = 150.0", "min_z_mm = 250.0", "min_z_mm < standoff_mm < max_z_mm"),
        ("stripe_half_window_px = 4", "stripe_half_window_px = 4\nbogus = 1", "vision.bogus"),
    ],
)
def test_config_errors_name_the_field(tmp_path, old, new, message):
    with pytest.raises(ConfigError) as info:
        load_sensor_model(_write_variant(tmp_path, old, new))
    assert message in str(info.value)
    assert str(tmp_path / "sensor.toml") in str(info.value)


def test_diagonal_cross_is_rejected(tmp_path):
    data = tomllib.loads(SENSOR_TOML.read_text())
    # Rotate both planes by 45° about the optical axis: the stripes run diagonally.
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    lines = SENSOR_TOML.read_text()
    for laser in data["lasers"]:
        n = np.array(laser["normal"])
        rotated = ", ".join(f"{x:.6f}" for x in R @ n)
        lines = lines.replace(
            f"normal = [{', '.join(str(x) for x in laser['normal'])}]", f"normal = [{rotated}]"
        )
    lines = lines.replace("origin_mm = [110.0, 110.0, 0.0]", "origin_mm = [0.0, 155.563492, 0.0]")
    path = tmp_path / "diag.toml"
    path.write_text(lines)
    with pytest.raises(ConfigError, match="diagonal"):
        load_sensor_model(path)
