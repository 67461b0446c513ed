"""Laser stripes: sub-pixel stripe centres, separated by laser, triangulated into 3D points in S.

The sensor model puts laser 0's stripe along the image rows and laser 1's along the columns
(within 30°). A row stripe is found column by column (its profile runs down the column), a column
stripe row by row, so the two stripes are told apart by direction:

1. coarse search on the half-resolution image (`cv2.pyrDown`): a pixel is a stripe candidate
   where it stands `stripe_min_contrast_dn` above both neighbours two pixels away across the
   stripe, is the maximum across, and the cross-stripe response dominates the along-stripe one
   (at the crossing both respond and the pixel is dropped); a step edge (hole rim) is no stripe
   because one of its sides is as bright as the peak;
2. at full resolution in each candidate's columns (rows): integer peak within ±2 px, a linear
   background through the ends of a ±(`stripe_half_window_px` + 2) px profile removed, then the
   maximum of the profile smoothed by a Gaussian of σ = `stripe_half_window_px`/3 px, found by
   Newton steps at continuous positions (unbiased for a symmetric profile, no pixel locking);
3. peaks with a sample at 255 are saturated and dropped (a specular glint saturates first);
4. undistort, intersect the ray with the laser plane; keep depths inside the working range.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from station.vision.camera import intersect_rays_plane, pixels_to_rays
from station.vision.quality import Reason
from station.vision.sensor import SensorModel

_SATURATED_DN = 255
_NEWTON_STEPS = 2  # from the parabola start, two steps reach < 0.001 px


@dataclass(frozen=True)
class Stripes:
    """Stripe centres of one image.

    uv_px: N×2 sub-pixel centres (col, row); laser: (N,) 0 or 1; points_s_mm: N×3 triangulated
    points in S; peak_dn: (N,) peak height above the local background; candidates: stripe peaks
    found before the saturation and depth checks; saturated_uv_px / saturated_laser: the peaks
    clipped at 255 (M×2 integer pixels, (M,) laser); clipped_fraction: share of the (half-res)
    image at 255, where no stripe can be seen.
    """

    uv_px: np.ndarray
    laser: np.ndarray
    points_s_mm: np.ndarray
    peak_dn: np.ndarray
    candidates: int
    saturated_uv_px: np.ndarray
    saturated_laser: np.ndarray
    clipped_fraction: float

    @property
    def saturated(self) -> int:
        """Number of stripe peaks clipped at 255."""
        return len(self.saturated_laser)

    @property
    def saturated_fraction(self) -> float:
        """Share of stripe peaks clipped at 255 (0 when there are none)."""
        return self.saturated / self.candidates if self.candidates else 0.0

    def count(self, laser: int) -> int:
        """Number of points of one laser."""
        return int(np.count_nonzero(self.laser == laser))


def half_resolution(image: np.ndarray) -> np.ndarray:
    """Gaussian half-resolution 8-bit image; pixel (i, j) sits at full-res (col 2j, row 2i)."""
    return cv2.pyrDown(image)


def _responses(small: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Contrast (DN, 8-bit, negative clipped to 0) of each half-res pixel over both neighbours
    two pixels away, down the columns (a stripe along the rows) and along the rows (a stripe
    along the columns); the borders are 0."""
    down = np.zeros_like(small)
    down[2:-2] = cv2.subtract(small[2:-2], cv2.max(small[:-4], small[4:]))
    along = np.zeros_like(small)
    along[:, 2:-2] = cv2.subtract(small[:, 2:-2], cv2.max(small[:, :-4], small[:, 4:]))
    return down, along


def _stripe_candidates(
    response: np.ndarray,
    other: np.ndarray,
    axis: int,
    min_contrast: float,
    full_shape: tuple[int, int],
    reach: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Full-resolution (fixed coordinate, coarse centre along `axis`) of the half-res pixels that
    peak across the stripe whose profile runs along image `axis` (0: down the columns), at least
    `reach` px from the image border along `axis`."""
    # response > min_contrast (for 8-bit DN: > floor(min_contrast)), in row-major order
    _, mask = cv2.threshold(response, float(np.floor(min_contrast)), 1, cv2.THRESH_BINARY)
    above = cv2.findNonZero(mask)
    cr = np.zeros((0, 2), np.intp) if above is None else above.reshape(-1, 2).astype(np.intp)
    c, r = cr[:, 0], cr[:, 1]
    n_along = response.shape[axis]
    a, b = (r, c) if axis == 0 else (c, r)  # a: index along the profile, b: the other
    inner = (a >= 1) & (a < n_along - 1)
    r, c, a, b = r[inner], c[inner], a[inner], b[inner]
    step = (1, 0) if axis == 0 else (0, 1)
    val = response[r, c]
    is_peak = (
        (val >= response[r - step[0], c - step[1]])
        & (val > response[r + step[0], c + step[1]])
        & (val > 2 * other[r, c].astype(np.int16))
    )
    a, b = a[is_peak], b[is_peak]
    size_along, size_other = full_shape[axis], full_shape[1 - axis]
    # Each half-res candidate covers two full-res lines across the stripe.
    fixed = np.concatenate([2 * b, 2 * b + 1])
    centre0 = np.concatenate([2 * a, 2 * a])
    keep = (centre0 >= reach) & (centre0 < size_along - reach) & (fixed < size_other)
    return fixed[keep], centre0[keep]


def _profiles(
    full: np.ndarray, fixed: np.ndarray, centre0: np.ndarray, axis: int, wide: int
) -> tuple[np.ndarray, np.ndarray]:
    """Integer peak (the brightest sample within ±2 px of `centre0`, along `axis`) and the 8-bit
    profile ±`wide` px around it (N×(2·wide + 1)), gathered from the flat image.

    An index before the border along `axis` wraps round, as numpy's negative indices do.
    """
    size = full.shape[axis]
    stride = full.shape[1] if axis == 0 else 1
    base = fixed * (1 if axis == 0 else full.shape[1])
    flat = full.reshape(-1)
    search = centre0[:, None] + np.arange(-2, 3)[None, :]
    peak_i = search[
        np.arange(len(search)), np.argmax(np.take(flat, base[:, None] + stride * search), axis=1)
    ]
    along = peak_i[:, None] + np.arange(-wide, wide + 1)[None, :]
    if len(along) and along.min() < 0:
        along = np.where(along < 0, along + size, along)
    return peak_i, np.take(flat, base[:, None] + stride * along)


def _subpixel_peaks(
    window_dn: np.ndarray, half: int, min_contrast: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sub-pixel offset (px from the window's middle), peak height above the local background
    (DN), good and saturated masks of N 8-bit profiles of 2·(`half` + 2) + 1 samples."""
    wide = half + 2
    saturated = np.any(window_dn[:, wide - 2 : wide + 3] == _SATURATED_DN, axis=1)
    window = window_dn.astype(np.float64)
    offsets = np.arange(-wide, wide + 1)
    # Linear background through the two samples at each end, then the maximum of the profile
    # smoothed by a Gaussian (σ = half/3 px) evaluated at continuous positions (Newton steps):
    # no pixel locking, unlike a centroid over a window fixed to the integer peak.
    left = 0.5 * (window[:, 0] + window[:, 1])
    right = 0.5 * (window[:, -2] + window[:, -1])
    ramp = (offsets + wide - 0.5) / (2 * wide - 1)
    w = window - left[:, None] - (right - left)[:, None] * ramp[None, :]
    height = w[:, wide]
    s2 = (half / 3.0) ** 2
    # Start: parabola through the three samples at the integer peak.
    wm, w0, wp = w[:, wide - 1], w[:, wide], w[:, wide + 1]
    denom = wm - 2.0 * w0 + wp
    x = np.clip(0.5 * (wm - wp) / np.where(denom < 0, denom, -1.0), -0.5, 0.5)
    w32, off32 = w.astype(np.float32), offsets.astype(np.float32)
    for _ in range(_NEWTON_STEPS):
        d = off32[None, :] - x[:, None].astype(np.float32)
        dd = d * d
        g = w32 * np.exp(np.float32(-0.5 / s2) * dd)
        slope = np.einsum("ij,ij->i", g, d)
        curve = np.einsum("ij,ij->i", g, dd) / np.float32(s2) - g.sum(axis=1)
        x = x - np.clip(slope / np.where(curve < 0, curve, -1.0), -1.0, 1.0)
    good = (height > min_contrast) & ~saturated & (np.abs(x) < 1.5)
    return x, height, good, saturated


def extract_stripes(
    image: np.ndarray, sensor: SensorModel, small: np.ndarray | None = None
) -> Stripes:
    """Find, separate and triangulate both stripes of an 8-bit image (frame S, mm).

    `small` is the image's `half_resolution` if the caller already has it.
    """
    if image.shape != sensor.image_shape:
        raise ValueError(
            f"image shape {image.shape} does not match the sensor {sensor.image_shape}"
        )
    if image.dtype != np.uint8:
        raise ValueError(f"expected an 8-bit mono image (uint8), got {image.dtype}")
    v = sensor.vision
    full = np.ascontiguousarray(image)
    if small is None:
        small = half_resolution(full)
    thr = v.stripe_min_contrast_dn
    half = v.stripe_half_window_px
    down, along = _responses(small)
    # Laser 0: stripe along the rows, profile down the columns; laser 1 the other way. Both
    # lasers' profiles are refined in one batch.
    fixed, peak_i, windows = [], [], []
    for axis, (response, other) in enumerate([(down, along), (along, down)]):
        f, c0 = _stripe_candidates(response, other, axis, thr, full.shape, half + 2)
        p, win = _profiles(full, f, c0, axis, half + 2)
        fixed.append(f)
        peak_i.append(p)
        windows.append(win)
    x, height, good, saturated = _subpixel_peaks(np.concatenate(windows), half, thr)
    laser_all = np.repeat([0, 1], [len(fixed[0]), len(fixed[1])])
    fixed_all, peak_all = np.concatenate(fixed), np.concatenate(peak_i)
    centre = peak_all + x
    # (col, row): laser 0's fixed coordinate is the column, laser 1's the row.
    uv = np.where(
        laser_all[good, None] == 0,
        np.column_stack([fixed_all[good], centre[good]]),
        np.column_stack([centre[good], fixed_all[good]]),
    ).astype(np.float64)
    laser = laser_all[good]
    peak = height[good]
    clipped_uv = np.where(
        laser_all[saturated, None] == 0,
        np.column_stack([fixed_all[saturated], peak_all[saturated]]),
        np.column_stack([peak_all[saturated], fixed_all[saturated]]),
    )
    clipped_laser = laser_all[saturated]
    candidates = len(uv) + len(clipped_laser)
    rays = pixels_to_rays(sensor, uv)
    P = np.full((len(uv), 3), np.nan)
    for k in (0, 1):
        sel = laser == k
        P[sel], _ = intersect_rays_plane(
            rays[sel], sensor.plane_normals[k], sensor.plane_offsets_mm[k]
        )
    wr = sensor.working_range
    with np.errstate(invalid="ignore"):
        inside = (P[:, 2] >= wr.min_z_mm) & (P[:, 2] <= wr.max_z_mm)
    return Stripes(
        uv_px=uv[inside],
        laser=laser[inside],
        points_s_mm=P[inside],
        peak_dn=peak[inside],
        candidates=candidates,
        saturated_uv_px=clipped_uv,
        saturated_laser=clipped_laser,
        clipped_fraction=float(np.count_nonzero(small >= _SATURATED_DN - 0.5) / small.size),
    )


def stripe_failure(stripes: Stripes, sensor: SensorModel) -> tuple[Reason, str] | None:
    """NO_STRIPE / SATURATED when a laser has too few points, else None."""
    need = sensor.vision.min_stripe_points
    counts = [stripes.count(0), stripes.count(1)]
    if min(counts) >= need // 2 and sum(counts) >= need:
        return None
    names = [p.name for p in sensor.lasers]
    detail = f"stripe points {names[0]}: {counts[0]}, {names[1]}: {counts[1]} (need {need // 2})"
    limit = sensor.vision.max_saturated_fraction
    if stripes.saturated_fraction > limit or stripes.clipped_fraction > limit:
        return Reason.SATURATED, (
            f"{detail}; {stripes.saturated_fraction:.0%} of stripe peaks and "
            f"{stripes.clipped_fraction:.0%} of the image at 255"
        )
    return Reason.NO_STRIPE, detail
