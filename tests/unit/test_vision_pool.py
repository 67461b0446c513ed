"""The vision pool measures what `measure_feature` measures, on worker processes or threads,
several images at once (shared-memory slots reused, never mixed up)."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest

from sim_devices.camera_render import render_hole, render_surface
from station.daemon.vision import VisionPool
from station.features import load_features
from station.geometry import from_rpy
from station.measurement import measure_feature
from station.vision.sensor import load_sensor_model

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def work():
    """Four images (holes and surfaces of the feature list) with their direct results."""
    sensor = load_sensor_model(ROOT / "config/sensors/line_cross_v1.toml")
    features = load_features(ROOT / "config/features.toml").features
    rng = np.random.default_rng(3)
    H_w_s = from_rpy(0.1, 0.2, 0.3, (100.0, 200.0, 300.0))
    items = []
    for i, f in enumerate(features[:4]):
        sheet = from_rpy(np.pi, 0.0, 0.2 * i, (0.3 * i, -0.2, 195.0 + 3 * i))
        if f.kind == "hole":
            image = render_hole(sensor, sheet, f.diameter_mm, rng)
        else:
            image = render_surface(sensor, sheet, rng)
        items.append((image, f, measure_feature(image, sensor, f, H_w_s, {"id": 1})))
    return sensor, H_w_s, items


@pytest.mark.parametrize("kind", ["process", "thread"])
def test_pool_matches_measure_feature(work, kind):
    sensor, H_w_s, items = work
    pool = VisionPool({f.robot: sensor for _, f, _ in items}, kind, workers=2)

    async def all_at_once():
        assert len(await pool.start()) == 2
        return await asyncio.gather(
            *(pool.measure(f.robot, image, f, H_w_s, {"id": 1}) for image, f, _ in items * 2)
        )

    try:
        got = asyncio.run(all_at_once())
    finally:
        pool.close()
    assert got == [want for _, _, want in items * 2]
    assert any(r["status"] != "NOT_MEASURED" for r in got)


def test_the_sensor_given_with_an_image_is_the_one_measured_with(work):
    """The robot's active sensor calibration, not the model the pool was started with."""
    sensor, H_w_s, items = work
    image, f, want = next(i for i in items if i[2]["status"] != "NOT_MEASURED")
    other = sensor.model_copy(update={"camera": sensor.camera.model_copy(update={"fx_px": 2900.0})})
    pool = VisionPool({f.robot: sensor}, "thread", workers=1)
    try:
        got = asyncio.run(pool.measure(f.robot, image, f, H_w_s, {"id": 1}, other))
        default = asyncio.run(pool.measure(f.robot, image, f, H_w_s, {"id": 1}))
    finally:
        pool.close()
    assert default == want
    assert got == measure_feature(image, other, f, H_w_s, {"id": 1})
    assert got != want
