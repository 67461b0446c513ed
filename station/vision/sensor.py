"""Sensor model of a line-cross vision sensor: camera, two laser planes, exposure, vision limits.

Frame S (the camera frame): origin at the projection centre, z along the optical axis toward the
scene, x along image columns, y along image rows; mm. Pixel centres are at integer (col, row)
coordinates (OpenCV convention). Distortion is OpenCV's (k1, k2, p1, p2, k3) model.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import Field, model_validator

from station.config import StrictModel, UnitVector, load_toml_model

# A stripe must run within this angle of an image axis (the stripe finder scans rows and columns).
MAX_STRIPE_AXIS_ANGLE_DEG = 30.0


class CameraSection(StrictModel):
    """Pinhole intrinsics (px) and OpenCV distortion coefficients."""

    width_px: int = Field(gt=16, le=16384)
    height_px: int = Field(gt=16, le=16384)
    fx_px: float = Field(gt=0)
    fy_px: float = Field(gt=0)
    cx_px: float
    cy_px: float
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0

    @model_validator(mode="after")
    def _principal_point_inside(self) -> CameraSection:
        if not (0 <= self.cx_px < self.width_px and 0 <= self.cy_px < self.height_px):
            raise ValueError(
                f"principal point ({self.cx_px}, {self.cy_px}) px lies outside the "
                f"{self.width_px}×{self.height_px} image"
            )
        return self


class LaserPlane(StrictModel):
    """A laser sheet in S: points p with normal · p = offset_mm; `normal` is normalised on load."""

    name: str = Field(pattern=r"^[A-Za-z0-9_-]{1,16}$")
    normal: UnitVector
    offset_mm: float

    @model_validator(mode="after")
    def _not_through_camera(self) -> LaserPlane:
        if abs(self.offset_mm) < 5.0:
            raise ValueError(
                f"plane {self.name} passes {abs(self.offset_mm):.3g} mm from the projection "
                "centre: no triangulation baseline"
            )
        return self


class LaserSheetSection(StrictModel):
    """Gaussian sheet profile (1σ half-thickness perpendicular to the plane, mm) and the point in S
    where both sheets leave the projector (mm)."""

    sigma_mm: float = Field(gt=0, le=2.0)
    origin_mm: tuple[float, float, float]


class WorkingRangeSection(StrictModel):
    """Nominal standoff and the depth band (z in S, mm) in which stripe points are accepted."""

    standoff_mm: float = Field(gt=0)
    min_z_mm: float = Field(gt=0)
    max_z_mm: float = Field(gt=0)

    @model_validator(mode="after")
    def _ordered(self) -> WorkingRangeSection:
        if not self.min_z_mm < self.standoff_mm < self.max_z_mm:
            raise ValueError(
                f"expected min_z_mm < standoff_mm < max_z_mm, got {self.min_z_mm}, "
                f"{self.standoff_mm}, {self.max_z_mm}"
            )
        return self


class ExposureSection(StrictModel):
    """Photometry at the nominal exposure (DN of the 8-bit image).

    `laser_peak_dn`: stripe peak on a white Lambertian surface facing the projector at the
    standoff; `ring_light_dn`: ring light on a white Lambertian surface facing the camera at the
    standoff. Both scale linearly with exposure time.
    """

    exposure_us: float = Field(gt=0)
    calibration_exposure_us: float = Field(
        default=250.0, gt=0, description="for the white calibration spheres (they clip sooner)"
    )
    laser_peak_dn: float = Field(ge=0)
    ring_light_dn: float = Field(ge=0)
    dark_dn: float = Field(ge=0, le=64)
    gain_dn_per_e: float = Field(gt=0)
    read_noise_dn: float = Field(ge=0)
    psf_sigma_px: float = Field(ge=0, le=5)
    speckle_contrast: float = Field(ge=0, le=1)


class VisionSection(StrictModel):
    """Limits of the measurement (what counts as a stripe, an edge, a good fit)."""

    stripe_min_contrast_dn: float = Field(default=20.0, gt=0)
    stripe_half_window_px: int = Field(default=4, ge=2, le=12)
    max_saturated_fraction: float = Field(default=0.25, gt=0, le=1)
    min_stripe_points: int = Field(default=40, ge=10)
    plane_inlier_mm: float = Field(default=0.2, gt=0)
    edge_min_contrast_dn: float = Field(default=12.0, gt=0)
    edge_min_coverage: float = Field(default=0.6, gt=0, le=1)
    diameter_tolerance_mm: float = Field(default=1.0, gt=0)
    surface_patch_radius_mm: float = Field(default=12.0, gt=0)
    sphere_max_rms_mm: float = Field(default=0.05, gt=0)


class SensorModel(StrictModel):
    """Everything known about one sensor: the vision code and the sim renderer both read it."""

    name: str
    camera: CameraSection
    lasers: tuple[LaserPlane, LaserPlane]
    laser_sheet: LaserSheetSection
    working_range: WorkingRangeSection
    exposure: ExposureSection
    vision: VisionSection = VisionSection()

    @model_validator(mode="after")
    def _cross_geometry(self) -> SensorModel:
        n1, n2 = (np.array(p.normal) for p in self.lasers)
        axis = np.cross(n1, n2)
        if np.linalg.norm(axis) < np.sin(np.radians(20.0)):
            raise ValueError("lasers: the two planes are within 20° of parallel, not a cross")
        origin = np.array(self.laser_sheet.origin_mm)
        for i, plane in enumerate(self.lasers):
            miss = float(np.array(plane.normal) @ origin - plane.offset_mm)
            if abs(miss) > 0.5:
                raise ValueError(
                    f"laser_sheet.origin_mm lies {miss:+.3f} mm off lasers[{i}] ({plane.name}); "
                    "the projector origin must be on both planes (within 0.5 mm)"
                )
        kinds = [self._stripe_axis(p) for p in self.lasers]
        if kinds != ["rows", "columns"]:
            raise ValueError(
                "lasers: lasers[0] must give a stripe along the image rows and lasers[1] one along "
                f"the columns (each within {MAX_STRIPE_AXIS_ANGLE_DEG:g}° at the standoff), got "
                f"{kinds}"
            )
        return self

    def _stripe_axis(self, plane: LaserPlane) -> str:
        """Image direction of the plane's stripe on a surface facing the camera at the standoff."""
        n = np.array(plane.normal)
        d = np.array([n[1], -n[0]])  # n × z, the stripe direction in the image (x, y)
        angle = np.degrees(np.arctan2(abs(d[1]), abs(d[0])))
        if angle <= MAX_STRIPE_AXIS_ANGLE_DEG:
            return "rows"
        if angle >= 90.0 - MAX_STRIPE_AXIS_ANGLE_DEG:
            return "columns"
        return f"diagonal ({angle:.0f}°)"

    @property
    def camera_matrix(self) -> np.ndarray:
        """3×3 OpenCV camera matrix K (px)."""
        c = self.camera
        return np.array([[c.fx_px, 0.0, c.cx_px], [0.0, c.fy_px, c.cy_px], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        """OpenCV distortion vector (k1, k2, p1, p2, k3)."""
        c = self.camera
        return np.array([c.k1, c.k2, c.p1, c.p2, c.k3])

    @property
    def plane_normals(self) -> np.ndarray:
        """2×3 unit normals of the laser planes (S)."""
        return np.array([p.normal for p in self.lasers])

    @property
    def plane_offsets_mm(self) -> np.ndarray:
        """(2,) plane offsets (mm): normal · p = offset for p on the plane."""
        return np.array([p.offset_mm for p in self.lasers])

    @property
    def image_shape(self) -> tuple[int, int]:
        """(rows, columns) of the image."""
        return self.camera.height_px, self.camera.width_px

    @property
    def laser_axis(self) -> tuple[np.ndarray, np.ndarray]:
        """Line where the two laser planes cross: (point at the standoff depth, unit direction)."""
        n, d = self.plane_normals, self.plane_offsets_mm
        direction = np.cross(n[0], n[1])
        direction /= np.linalg.norm(direction)
        if direction[2] < 0:
            direction = -direction
        A = np.vstack([n, [0.0, 0.0, 1.0]])
        point = np.linalg.solve(A, np.r_[d, self.working_range.standoff_mm])
        return point, direction


def load_sensor_model(path: str | Path) -> SensorModel:
    """Read and validate a sensor TOML (errors name the file and the dotted field)."""
    return load_toml_model(path, SensorModel)
