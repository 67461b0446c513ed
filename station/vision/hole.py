"""Hole centre, normal and diameter in S from one image of the laser cross on a sheet.

1. Stripes → 3D points → robust surface plane (points through the hole fall off it).
2. The hole: the dark region (ring-light image) of about the nominal size, thresholded halfway
   between the sheet's level beside the stripes and the darkest pixels, on the quarter-res image;
   its outline gives a first ellipse. The inside of a hole must be darker than half the sheet.
3. Sub-pixel edge: intensity profiles across that ellipse (bilinear samples every 0.5 px over
   ±6 px). A first crossing halfway between the profile's inner and outer ends; then the level
   1.5 px inside that crossing (the hole's wall where it shows: a thick sheet seen at an angle
   shows a band of wall inside the front rim) and the crossing halfway between it and the sheet:
   the front rim at 50 % coverage. Profiles that meet a stripe, a glint or the image border are
   dropped.
4. Edge pixels → rays → onto the surface plane → circle fit in that plane (outliers beyond 4σ
   dropped once) → centre, normal (toward the sensor), diameter.

The naive baseline on the same edge points, kept for comparison: ellipse fitted to the
undistorted edge pixels, its centre's ray intersected with the plane (biased under tilt, since
the centre of the image ellipse is not the image of the circle's centre).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from station.geometry import GeometryError, fit_circle_2d, plane_basis
from station.vision.camera import intersect_rays_plane, pixels_to_rays
from station.vision.quality import Quality, Reason
from station.vision.robust import robust_plane
from station.vision.sensor import SensorModel, VisionSection
from station.vision.stripes import extract_stripes, half_resolution, stripe_failure

_PROFILE_HALF_PX = 10.0
_PROFILE_STEP_PX = 0.5
_END_SAMPLES = 4  # samples at each end of a profile that give its inner and outer level
_STRIPE_CLEARANCE_PX = 8.0  # profiles closer than this to a stripe centre are not used
_TINY = 4.0  # quarter-resolution pixel in full-resolution pixels
_INNER_OFFSET_PX = 2.0  # the level inside the rim is read this far in from the first crossing


@dataclass(frozen=True)
class HoleResult:
    """A hole in S: centre (mm), unit normal toward the sensor, diameter (mm); None when failed.

    `baseline_centre_s_mm` is the naive ellipse-centre estimate on the same edge (diagnostic).
    """

    quality: Quality
    centre_s_mm: np.ndarray | None = None
    normal_s: np.ndarray | None = None
    diameter_mm: float | None = None
    baseline_centre_s_mm: np.ndarray | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        """True when the hole was measured."""
        return self.quality.ok


def _fail(reason: Reason, detail: str, **figures: Any) -> HoleResult:
    return HoleResult(quality=Quality(reason=reason, detail=detail, **figures))


def measure_hole(image: np.ndarray, sensor: SensorModel, nominal_diameter_mm: float) -> HoleResult:
    """Measure the round hole nearest the nominal size in an 8-bit image (frame S, mm)."""
    if not nominal_diameter_mm > 0:
        raise ValueError(f"nominal_diameter_mm must be positive, got {nominal_diameter_mm!r}")
    v = sensor.vision
    small = half_resolution(image)
    stripes = extract_stripes(image, sensor, small)
    figures: dict[str, Any] = {
        "stripe_points": len(stripes.laser),
        "saturated_fraction": stripes.saturated_fraction,
    }
    failed = stripe_failure(stripes, sensor)
    if failed:
        return _fail(*failed, **figures)
    try:
        plane, inliers = robust_plane(stripes.points_s_mm, v.plane_inlier_mm)
    except GeometryError as exc:
        return _fail(Reason.FIT_FAILED, f"surface plane: {exc}", **figures)
    n = plane.normal if plane.normal @ plane.centroid < 0 else -plane.normal
    offset = float(n @ plane.centroid)
    figures["plane_rms_mm"] = plane.rms_mm

    tiny = cv2.pyrDown(small)  # quarter resolution: enough to find and outline the hole
    sheet_dn = _sheet_level(tiny, stripes.uv_px[inliers])
    black_dn = sensor.exposure.dark_dn
    if sheet_dn - black_dn < 2.0 * v.edge_min_contrast_dn:
        return _fail(
            Reason.LOW_CONTRAST,
            f"sheet {sheet_dn:.0f} DN over a black level of {black_dn:.0f} DN: too dark to see "
            "a hole edge (ring light?)",
            contrast_dn=sheet_dn - black_dn,
            **figures,
        )
    dark_dn = _percentile_dn(tiny, 0.1)
    if dark_dn > black_dn + 0.5 * (sheet_dn - black_dn):
        return _fail(
            Reason.HOLE_NOT_FOUND,
            f"nothing in the image is darker than half the sheet level ({sheet_dn:.0f} DN)",
            **figures,
        )
    blob = _find_hole_blob(tiny, 0.5 * (sheet_dn + dark_dn), sensor, n, offset, nominal_diameter_mm)
    if isinstance(blob, tuple):
        return _fail(*blob, **figures)

    ellipse = cv2.fitEllipse(blob)
    edge_uv, contrast, coverage = _subpixel_edge(image, ellipse, stripes.uv_px, v)
    figures["contrast_dn"] = contrast
    figures["edge_coverage"] = coverage
    if contrast < v.edge_min_contrast_dn:
        return _fail(Reason.LOW_CONTRAST, f"median edge step {contrast:.1f} DN", **figures)
    if coverage < v.edge_min_coverage or len(edge_uv) < 12:
        return _fail(
            Reason.PARTIAL_EDGE,
            f"edge found on {coverage:.0%} of the rim (need {v.edge_min_coverage:.0%})",
            **figures,
        )

    rays = pixels_to_rays(sensor, edge_uv)
    E, _ = intersect_rays_plane(rays, n, offset)
    u, w = plane_basis(n)
    origin = plane.centroid
    Q = np.column_stack([(E - origin) @ u, (E - origin) @ w])
    try:
        circle = fit_circle_2d(Q)
        sigma = max(1.4826 * float(np.median(np.abs(circle.residuals))), 1e-4)
        keep = np.abs(circle.residuals) < 4.0 * sigma
        if not np.all(keep):
            circle = fit_circle_2d(Q[keep])
    except GeometryError as exc:
        return _fail(Reason.FIT_FAILED, f"edge circle: {exc}", **figures)
    centre = origin + circle.center[0] * u + circle.center[1] * w
    diameter = 2.0 * circle.radius
    figures.update(
        points_used=int(keep.sum()),
        residual_rms_mm=circle.rms,
        diameter_error_mm=diameter - nominal_diameter_mm,
    )
    if abs(diameter - nominal_diameter_mm) > v.diameter_tolerance_mm:
        return _fail(
            Reason.DIAMETER_MISMATCH,
            f"diameter {diameter:.3f} mm, nominal {nominal_diameter_mm:.3f} mm "
            f"(tolerance ±{v.diameter_tolerance_mm:g} mm)",
            **figures,
        )
    return HoleResult(
        quality=Quality(**figures),
        centre_s_mm=centre,
        normal_s=n,
        diameter_mm=diameter,
        baseline_centre_s_mm=_ellipse_baseline(sensor, rays[keep], n, offset),
    )


def _sheet_level(tiny: np.ndarray, stripe_uv_px: np.ndarray) -> float:
    """Ring-light level of the sheet (DN): median of the quarter-res image beside the stripes."""
    h, w = tiny.shape
    beside = np.vstack([stripe_uv_px + (12.0, 12.0), stripe_uv_px - (12.0, 12.0)]) / _TINY
    c = np.clip(np.rint(beside[:, 0]).astype(int), 0, w - 1)
    r = np.clip(np.rint(beside[:, 1]).astype(int), 0, h - 1)
    return float(np.median(tiny[r, c])) if len(r) else 0.0


def _percentile_dn(image: np.ndarray, q: float) -> float:
    """`np.percentile(image, q)` (linear, the same value) of an 8-bit image, from its histogram."""
    n = image.size
    cum = np.cumsum(cv2.calcHist([image], [0], None, [256], [0, 256]).ravel())
    at = np.true_divide(q, 100) * (n - 1)
    lo = int(np.floor(at))
    t = at - lo
    a, b = np.searchsorted(cum, [lo, min(lo + 1, n - 1)], side="right").astype(np.float64)
    return float(b - (b - a) * (1 - t) if t >= 0.5 else a + (b - a) * t)


def _find_hole_blob(
    tiny: np.ndarray,
    threshold_dn: float,
    sensor: SensorModel,
    n: np.ndarray,
    offset_mm: float,
    diameter_mm: float,
) -> np.ndarray | tuple[Reason, str]:
    """Outline (full-res px, K×1×2 float32) of the dark region matching the nominal hole."""
    mask = (tiny < threshold_dn).astype(np.uint8)
    count, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if count <= 1:
        return Reason.HOLE_NOT_FOUND, "no dark region below the sheet level"
    # Expected area (quarter-res px²) of the nominal hole on the plane, seen at each blob's centre.
    uv_full = _TINY * centroids[1:]
    rays = pixels_to_rays(sensor, uv_full)
    P, valid = intersect_rays_plane(rays, n, offset_mm)
    f2 = sensor.camera.fx_px * sensor.camera.fy_px / _TINY**2
    with np.errstate(invalid="ignore"):
        cos = np.abs(rays @ n) / np.linalg.norm(rays, axis=1)
        expected = np.pi * (0.5 * diameter_mm) ** 2 * f2 * cos / np.maximum(P[:, 2], 1.0) ** 2
    area = stats[1:, cv2.CC_STAT_AREA].astype(float)
    ratio = np.where(valid, area / expected, np.inf)
    plausible = (ratio > 0.4) & (ratio < 2.5)
    if not np.any(plausible):
        return Reason.HOLE_NOT_FOUND, (
            f"no dark region of the nominal Ø{diameter_mm:g} mm hole's size "
            f"(about {np.nanmedian(expected):.0f} quarter-res px²)"
        )
    best = int(np.argmin(np.where(plausible, np.abs(np.log(ratio)), np.inf)))
    x, y, bw, bh = stats[best + 1, :4]
    rows, cols = tiny.shape
    if x == 0 or y == 0 or x + bw >= cols or y + bh >= rows:
        return Reason.PARTIAL_EDGE, "the hole is cut by the image border"
    blob = (labels[y : y + bh, x : x + bw] == best + 1).astype(np.uint8)
    contours, _ = cv2.findContours(blob, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    outline = max(contours, key=len).astype(np.float32) + np.float32([x, y])  # type: ignore[arg-type]  # an array at run time
    if len(outline) < 8:
        return Reason.HOLE_NOT_FOUND, "dark region too small to outline"
    return _TINY * outline


def _subpixel_edge(
    image: np.ndarray, ellipse: tuple[Any, ...], stripe_uv_px: np.ndarray, v: VisionSection
) -> tuple[np.ndarray, float, float]:
    """Sub-pixel rim points (N×2 px) across the first ellipse, median step (DN), coverage.

    Coverage: share of the profiles clear of the stripes that gave an edge point.
    """
    (cx, cy), (d1, d2), angle_deg = ellipse
    a, b = 0.5 * d1, 0.5 * d2
    phi = np.radians(angle_deg)
    perimeter = np.pi * (a + b)
    m = int(np.clip(perimeter / 1.5, 120, 1440))
    theta = np.linspace(0.0, 2 * np.pi, m, endpoint=False)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(phi), np.sin(phi)
    ex, ey = a * ct, b * st
    px, py = cx + cp * ex - sp * ey, cy + sp * ex + cp * ey
    nx, ny = b * ct, a * st  # outward normal of the ellipse in its own axes
    nn = np.hypot(nx, ny)
    nx, ny = (cp * nx - sp * ny) / nn, (sp * nx + cp * ny) / nn
    s = np.arange(-_PROFILE_HALF_PX, _PROFILE_HALF_PX + 1e-9, _PROFILE_STEP_PX)
    mx = (px[:, None] + s[None, :] * nx[:, None]).astype(np.float32)
    my = (py[:, None] + s[None, :] * ny[:, None]).astype(np.float32)
    rows, cols = image.shape
    # A profile is straight: its extremes are its ends.
    mx_lo, mx_hi = np.minimum(mx[:, 0], mx[:, -1]), np.maximum(mx[:, 0], mx[:, -1])
    my_lo, my_hi = np.minimum(my[:, 0], my[:, -1]), np.maximum(my[:, 0], my[:, -1])
    inside = (mx_lo >= 0) & (my_lo >= 0) & (mx_hi <= cols - 1) & (my_hi <= rows - 1)
    # Bilinear samples from a float copy of the region around the ellipse.
    x0 = int(np.clip(np.floor(mx_lo.min()), 0, cols - 1))
    y0 = int(np.clip(np.floor(my_lo.min()), 0, rows - 1))
    x1 = int(np.clip(np.ceil(mx_hi.max()) + 2, x0 + 1, cols))
    y1 = int(np.clip(np.ceil(my_hi.max()) + 2, y0 + 1, rows))
    roi = image[y0:y1, x0:x1].astype(np.float32)
    prof = cv2.remap(roi, mx - x0, my - y0, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    prof = prof.astype(np.float64)
    lo = prof[:, :_END_SAMPLES].mean(axis=1)
    hi = prof[:, -_END_SAMPLES:].mean(axis=1)
    step = hi - lo
    # Steady ends and no bump between them (a stripe or a glint crossing the profile).
    steady = (prof[:, :_END_SAMPLES].std(axis=1) < 0.2 * np.abs(step)) & (
        prof[:, -_END_SAMPLES:].std(axis=1) < 0.2 * np.abs(step)
    )
    no_bump = prof.max(axis=1) < hi + 0.3 * np.abs(step)  # a dark wall band is allowed
    clear = _clear_of_stripes(px, py, stripe_uv_px, image.shape)
    # The front rim is the outermost step down from the sheet: the outermost crossing of the
    # level a quarter of the way down from the sheet (a wall is darker than that).
    t0, has0 = _upward_crossing(prof, s, lo + 0.75 * step, np.full(m, s[-1]))
    # Level just inside the rim (the hole's wall where it shows, else what lies behind), then
    # the crossing halfway between it and the sheet: the rim at 50 % coverage even with a wall.
    inner = _sample_rows(prof, s, t0 - _INNER_OFFSET_PX)
    t, has = _upward_crossing(prof, s, 0.5 * (hi + inner), t0)
    good = inside & steady & no_bump & clear & has0 & has & (step > v.edge_min_contrast_dn)
    coverage = float(good.sum() / max(clear.sum(), 1))
    contrast = float(np.median(step[inside & clear])) if np.any(inside & clear) else 0.0
    uv = np.column_stack([px + t * nx, py + t * ny])[good]
    return uv, contrast, coverage


def _upward_crossing(
    prof: np.ndarray, s: np.ndarray, level: np.ndarray, near: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per profile: position (px along s) where it rises through `level`, the crossing nearest
    `near`, linearly interpolated; and whether there is one."""
    above = prof >= level[:, None]
    cross = ~above[:, :-1] & above[:, 1:]
    mids = s[:-1] + 0.5 * (s[1] - s[0])
    dist = np.where(cross, np.abs(mids[None, :] - near[:, None]), np.inf)
    j = np.argmin(dist, axis=1)
    rows = np.arange(len(prof))
    has = np.isfinite(dist[rows, j])
    p0, p1 = prof[rows, j], prof[rows, j + 1]
    frac = (level - p0) / np.where(p1 > p0, p1 - p0, 1.0)
    return s[j] + frac * (s[1] - s[0]), has


def _sample_rows(prof: np.ndarray, s: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Linear interpolation of each profile row at its own position `at` (px along s)."""
    f = np.clip((at - s[0]) / (s[1] - s[0]), 0.0, len(s) - 1.000001)
    j = f.astype(int)
    w = f - j
    rows = np.arange(len(prof))
    return (1.0 - w) * prof[rows, j] + w * prof[rows, j + 1]


def _clear_of_stripes(
    px: np.ndarray, py: np.ndarray, stripe_uv_px: np.ndarray, shape: tuple[int, int]
) -> np.ndarray:
    """True for rim points about `_STRIPE_CLEARANCE_PX` or more away from every stripe centre."""
    rows, cols = (shape[0] + 3) // 4, (shape[1] + 3) // 4
    mask: np.ndarray = np.zeros((rows, cols), np.uint8)
    q = np.rint(stripe_uv_px / _TINY).astype(int)
    ok = (q[:, 0] >= 0) & (q[:, 0] < cols) & (q[:, 1] >= 0) & (q[:, 1] < rows)
    mask[q[ok, 1], q[ok, 0]] = 1
    k = 2 * int(np.ceil(_STRIPE_CLEARANCE_PX / _TINY)) + 1
    mask = cv2.dilate(mask, np.ones((k, k), np.uint8))
    c = np.clip(np.rint(px / _TINY).astype(int), 0, cols - 1)
    r = np.clip(np.rint(py / _TINY).astype(int), 0, rows - 1)
    return mask[r, c] == 0


def _ellipse_baseline(
    sensor: SensorModel, rays: np.ndarray, n: np.ndarray, offset_mm: float
) -> np.ndarray:
    """Naive centre: ellipse through the undistorted edge, its centre's ray onto the plane."""
    K = sensor.camera_matrix
    ideal = (rays[:, :2] * (K[0, 0], K[1, 1]) + (K[0, 2], K[1, 2])).astype(np.float32)
    (ex, ey), _, _ = cv2.fitEllipse(ideal)
    ray = np.array([[(ex - K[0, 2]) / K[0, 0], (ey - K[1, 2]) / K[1, 1], 1.0]])
    P, _ = intersect_rays_plane(ray, n, offset_mm)
    return P[0]
