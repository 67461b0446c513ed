"""A sensor's calibration from its captured board views: detection, intrinsics, laser planes.

Pure: images in, a `SensorCalibrationRecord` out, or a SensorCalibrationError that names what to
redo (a view, a plane) and nothing half-made.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from station.sensorcal.board import CharucoSection
from station.sensorcal.detect import detect_board
from station.sensorcal.errors import SensorCalibrationError
from station.sensorcal.intrinsics import (
    IntrinsicsFit,
    bundle_adjust,
    calibrate_opencv,
    check_view_geometry,
    refuse_outlier_views,
)
from station.sensorcal.laser import StripeSettings, fit_laser_plane, pixels_on_board, stripe_pixels
from station.sensorcal.record import (
    LaserPlaneRecord,
    MethodFigures,
    SensorCalibrationRecord,
)
from station.vision.sensor import CameraSection, SensorModel

_TIE_PX = 1e-4


@dataclass(frozen=True)
class CapturedView:
    """One view: the ring-light image (board) and, if taken, the laser-only image (stripes),
    both at the same sensor pose."""

    name: str
    ring_image: np.ndarray
    laser_image: np.ndarray | None = None


@dataclass(frozen=True)
class CalibrationSettings:
    min_views: int = 8
    min_corners: int = 20
    min_tilt_range_deg: float = 20.0
    max_view_rms_px: float = 0.3
    min_laser_views: int = 3
    stripes: StripeSettings = field(default_factory=StripeSettings)


def choose(cv_fit: IntrinsicsFit, ba_fit: IntrinsicsFit) -> IntrinsicsFit:
    """The fit with the lower reprojection RMS; on a tie (1e-4 px) the bundle adjustment."""
    return cv_fit if cv_fit.rms_px < ba_fit.rms_px - _TIE_PX else ba_fit


def calibrate_sensor(
    views: list[CapturedView],
    nominal: SensorModel,
    board: CharucoSection,
    settings: CalibrationSettings = CalibrationSettings(),
) -> SensorCalibrationRecord:
    """Calibrate one sensor from its views (see the module docstring for the errors)."""
    if len(views) < settings.min_views:
        raise SensorCalibrationError(f"too few views: {len(views)}, need ≥ {settings.min_views}")
    names = [v.name for v in views]
    if len(set(names)) != len(names):
        raise SensorCalibrationError(f"views: names must be unique, got {names}")
    model = (nominal.camera_matrix, nominal.dist_coeffs)
    board_views = [
        detect_board(v.ring_image, board, v.name, min_corners=settings.min_corners, camera=model)
        for v in views
    ]
    size = (nominal.camera.width_px, nominal.camera.height_px)
    cv_fit = calibrate_opencv(board_views, size)
    ba_fit = bundle_adjust(
        board_views, nominal.camera_matrix, nominal.dist_coeffs, board_size_mm=board.size_mm
    )
    fit = choose(cv_fit, ba_fit)
    check_view_geometry(
        board_views,
        fit,
        min_views=settings.min_views,
        min_tilt_range_deg=settings.min_tilt_range_deg,
    )
    refuse_outlier_views(fit, max_view_rms_px=settings.max_view_rms_px)
    lasers = _laser_planes(views, nominal, fit, board, settings)
    K, dist = fit.camera_matrix, fit.dist_coeffs
    camera = CameraSection(
        width_px=size[0],
        height_px=size[1],
        fx_px=float(K[0, 0]),
        fy_px=float(K[1, 1]),
        cx_px=float(K[0, 2]),
        cy_px=float(K[1, 2]),
        k1=float(dist[0]),
        k2=float(dist[1]),
        p1=float(dist[2]),
        p2=float(dist[3]),
        k3=float(dist[4]),
    )
    cov = fit.covariance
    return SensorCalibrationRecord(
        sensor=nominal.name,
        board=board.name,
        camera=camera,
        lasers=lasers,
        method=fit.method,
        reprojection_rms_px=fit.rms_px,
        view_rms_px=fit.view_rms_px,
        compared=tuple(_figures(f) for f in (cv_fit, ba_fit)),
        intrinsics_covariance=None if cov is None else tuple(map(tuple, cov.tolist())),
        views=tuple(names),
        board_bow_mm=fit.bow_mm,
    )


def _figures(fit: IntrinsicsFit) -> MethodFigures:
    K = fit.camera_matrix
    return MethodFigures(
        method=fit.method,
        rms_px=fit.rms_px,
        fx_px=float(K[0, 0]),
        fy_px=float(K[1, 1]),
        cx_px=float(K[0, 2]),
        cy_px=float(K[1, 2]),
    )


def _laser_planes(
    views: list[CapturedView],
    nominal: SensorModel,
    fit: IntrinsicsFit,
    board: CharucoSection,
    settings: CalibrationSettings,
) -> tuple[LaserPlaneRecord, LaserPlaneRecord]:
    planes = [(np.array(p.normal), p.offset_mm) for p in nominal.lasers]
    K, dist = fit.camera_matrix, fit.dist_coeffs
    out = []
    for k, (plane, along) in enumerate(zip(nominal.lasers, ("rows", "columns"), strict=True)):
        points: dict[str, np.ndarray] = {}
        for v in views:
            if v.laser_image is None:
                continue
            H = fit.poses[v.name]
            uv = stripe_pixels(
                v.laser_image, v.ring_image, K, dist, H, planes, k, along, settings.stripes
            )
            points[v.name] = pixels_on_board(uv, K, dist, H, fit.bow_mm or 0.0, board.size_mm)
        pf = fit_laser_plane(
            plane.name, points, np.array(plane.normal), min_views=settings.min_laser_views
        )
        out.append(
            LaserPlaneRecord(
                name=pf.name,
                normal=(float(pf.normal[0]), float(pf.normal[1]), float(pf.normal[2])),
                offset_mm=pf.offset_mm,
                rms_mm=pf.rms_mm,
                n_points=pf.n_points,
                n_outliers=pf.n_outliers,
                sigma_angle_deg=pf.sigma_angle_deg,
                sigma_offset_mm=pf.sigma_offset_mm,
                spread_mm=pf.spread_mm,
                view_rms_mm=pf.view_rms_mm,
            )
        )
    return out[0], out[1]
