"""The sim's one image formation (sim_devices/exposure.py), used by both renderers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim_devices.board_render import SensorTruth
from sim_devices.exposure import Photometry, expose
from station.vision.sensor import load_sensor_model

SENSOR_TOML = Path(__file__).resolve().parents[2] / "config" / "sensors" / "line_cross_v1.toml"
PHOTOMETRY = Photometry(
    exposure_us=500.0, psf_sigma_px=0.8, gain_dn_per_e=0.25, read_noise_dn=1.5, dark_dn=4.0
)


def test_noise_free_image_is_scaled_blurred_offset_and_rounded():
    radiance = np.zeros((40, 60), dtype=np.float32)
    radiance[:, 30:] = 100.0
    img = expose(radiance, PHOTOMETRY, np.random.default_rng(0), exposure_us=1000.0, noise=False)
    assert img.dtype == np.uint8
    assert img.shape == (40, 60)
    # flat regions: 2 × 100 DN + 4 DN black, rounded; the blur spreads the step over a few pixels
    assert np.all(img[:, :25] == 4)
    assert np.all(img[:, 35:] == 204)
    assert 4 < img[20, 29] < 104 < img[20, 30] < 204
    # the nominal exposure when none is given; saturation at 255
    nominal = expose(radiance * 2, PHOTOMETRY, np.random.default_rng(0), noise=False)
    assert np.all(nominal[:, 35:] == 204)
    clipped = expose(radiance * 3, PHOTOMETRY, np.random.default_rng(0), 1000.0, False)
    assert np.all(clipped[:, 35:] == 255)


def test_noise_is_shot_plus_read_noise():
    flat = np.full((400, 400), 80.0)
    p = Photometry(
        exposure_us=500.0, psf_sigma_px=0.0, gain_dn_per_e=0.25, read_noise_dn=1.5, dark_dn=10.0
    )
    img = expose(flat, p, np.random.default_rng(3)).astype(float)
    assert img.mean() == pytest.approx(90.0, abs=0.05)
    # variance: 80 · 0.25 (shot) + 1.5² (read) + 1/12 (rounding)
    assert img.var() == pytest.approx(80 * 0.25 + 1.5**2 + 1 / 12, rel=0.03)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="exposure_us must be positive"):
        expose(np.zeros((4, 4)), PHOTOMETRY, np.random.default_rng(0), exposure_us=0.0)
    with pytest.raises(ValueError, match="radiance: expected an H×W image"):
        expose(np.zeros(16), PHOTOMETRY, np.random.default_rng(0))


def test_both_renderers_read_the_sensor_files_photometry():
    model = load_sensor_model(SENSOR_TOML)
    from_file = Photometry.from_section(model.exposure)
    assert SensorTruth.from_model(model).photometry == from_file
    assert from_file.exposure_us == model.exposure.exposure_us
    assert from_file.psf_sigma_px == model.exposure.psf_sigma_px
