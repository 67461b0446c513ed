"""The sim's image formation after the scene: what the sensor makes of its radiance (sim only).

One pipeline for every renderer (sim_devices/camera_render.py, sim_devices/board_render.py):
radiance (DN at the nominal exposure, float) → exposure scaling (linear in the exposure time) →
Gaussian lens blur (σ `psf_sigma_px`, replicated border) → shot noise (variance = signal ·
`gain_dn_per_e`) plus read noise (σ `read_noise_dn`) → black level (`dark_dn`) → rounding to
8 bits with saturation at 0 and 255. float32 throughout, one operation order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np


@dataclass(frozen=True)
class Photometry:
    """A sensor's photometry at its nominal `exposure_us` (µs): lens blur (px), gain (DN per
    electron), read noise (DN rms), black level (DN)."""

    exposure_us: float
    psf_sigma_px: float
    gain_dn_per_e: float
    read_noise_dn: float
    dark_dn: float

    @classmethod
    def from_section(cls, section: Any) -> Photometry:
        """From any object with these field names (the sensor file's `[exposure]` table)."""
        return cls(
            *(
                float(getattr(section, k))
                for k in ("exposure_us", "psf_sigma_px", "gain_dn_per_e", "read_noise_dn",
                          "dark_dn")
            )
        )  # fmt: skip


def expose(
    radiance: np.ndarray,
    photometry: Photometry,
    rng: np.random.Generator,
    exposure_us: float | None = None,
    noise: bool = True,
) -> np.ndarray:
    """8-bit image (H×W uint8) of a radiance image (H×W, DN at the nominal exposure), taken at
    `exposure_us` (None: the nominal exposure); `noise` False leaves out shot and read noise."""
    p = photometry
    img = np.array(radiance, dtype=np.float32)
    if img.ndim != 2:
        raise ValueError(f"radiance: expected an H×W image, got shape {img.shape}")
    if exposure_us is not None:
        if not exposure_us > 0:
            raise ValueError(f"exposure_us must be positive, got {exposure_us!r}")
        img *= np.float32(exposure_us / p.exposure_us)
    if p.psf_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), p.psf_sigma_px, borderType=cv2.BORDER_REPLICATE)
    if noise:
        var = np.maximum(img, np.float32(0.0)) * np.float32(p.gain_dn_per_e)
        var += np.float32(p.read_noise_dn**2)
        img += np.sqrt(var) * rng.standard_normal(img.shape, dtype=np.float32)
    img += np.float32(p.dark_dn + 0.5)
    return np.clip(img, 0, 255).astype(np.uint8)
