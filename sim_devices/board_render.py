"""Renderer of the ChArUco calibration board as a sensor sees it (sim only).

Its camera is the sim's own optics (`sim_devices.optics.Optics`: pinhole with radial k1, k2, k3
and tangential p1, p2 distortion, written from the sensor model's equations), so that the sim
never uses the projection code it checks (station.vision, station.sensorcal).

Per pixel the distorted pixel is undistorted (`Optics.pixel_rays`), its ray meets the true board
(pitch scaled, bowed), and the print's albedo there is looked up exactly (square parity, marker
bits of the OpenCV dictionary: the same layout a printed OpenCV board has).
Pixels on an edge are supersampled (n sub-rays on a Fibonacci lattice, from the local Jacobian
of the ray map).
Light: the ring light at the lens (albedo · cos · (standoff/distance)²), the two laser sheets of
the true laser planes (Gaussian profile of the distance to the plane, Lambertian, 1/distance² from
the projector, multiplicative speckle). Then the lens blur, exposure, shot and read noise, black
level, 8-bit rounding and saturation. Outside the board: nothing lit (0 DN above black).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from sim_devices.exposure import Photometry, expose
from sim_devices.optics import Optics


@dataclass(frozen=True)
class BoardTruth:
    """The board as it is: certified layout (mm) with its true pitch scale and bow.

    Frame b as in the station's board model: origin at the pattern's top-left outer corner, x
    along the squares_x columns, y along the rows, z into the board; the bow lifts the pattern's
    centre toward the sensor (−z_b) by `bow_mm` relative to its corners.
    """

    squares_x: int
    squares_y: int
    square_mm: float
    marker_mm: float
    margin_mm: float
    dictionary: str
    pitch_scale_ppm: float
    bow_mm: float
    albedo_white: float
    albedo_black: float
    _bits: np.ndarray = field(init=False, repr=False, compare=False)
    _ids: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        ids = -np.ones((self.squares_y, self.squares_x), dtype=int)
        n = 0
        for iy in range(self.squares_y):
            for ix in range(self.squares_x):
                if (ix + iy) % 2 == 1:  # white squares hold the markers, row by row
                    ids[iy, ix] = n
                    n += 1
        size = d.markerSize
        bits = np.zeros((n, size + 2, size + 2), dtype=bool)  # True: white; border black
        for k in range(n):
            inner = cv2.aruco.Dictionary_getBitsFromByteList(d.bytesList[k : k + 1], size)
            bits[k, 1:-1, 1:-1] = np.asarray(inner).reshape(size, size) > 0
        object.__setattr__(self, "_bits", bits)
        object.__setattr__(self, "_ids", ids)

    @property
    def scale(self) -> float:
        return 1.0 + 1e-6 * self.pitch_scale_ppm

    def height_mm(self, x_b: np.ndarray, y_b: np.ndarray) -> np.ndarray:
        """z_b of the true surface at (x_b, y_b): a spherical bow, −bow_mm at the centre."""
        w, h = self.squares_x * self.square_mm, self.squares_y * self.square_mm
        rho2 = ((x_b - 0.5 * w) ** 2 + (y_b - 0.5 * h) ** 2) / (0.25 * (w * w + h * h))
        return -self.bow_mm * (1.0 - rho2)

    def albedo(self, x_b: np.ndarray, y_b: np.ndarray) -> np.ndarray:
        """Albedo at true board points (x_b, y_b) mm; 0 off the board (margin included)."""
        u, v = x_b / self.scale, y_b / self.scale  # printed (nominal) coordinates
        s, m = self.square_mm, self.margin_mm
        out = np.zeros(u.shape)
        w, h = self.squares_x * s, self.squares_y * s
        on_board = (u >= -m) & (u < w + m) & (v >= -m) & (v < h + m)
        out[on_board] = self.albedo_white
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        ix = np.clip(np.floor(u / s).astype(int), 0, self.squares_x - 1)
        iy = np.clip(np.floor(v / s).astype(int), 0, self.squares_y - 1)
        out[inside & ((ix + iy) % 2 == 0)] = self.albedo_black
        ids = self._ids[iy, ix]
        cells = self._bits.shape[1]
        cell = self.marker_mm / cells
        off = 0.5 * (s - self.marker_mm)
        cu = np.floor((u - ix * s - off) / cell).astype(int)
        cv = np.floor((v - iy * s - off) / cell).astype(int)
        in_marker = inside & (ids >= 0) & (cu >= 0) & (cu < cells) & (cv >= 0) & (cv < cells)
        k = np.flatnonzero(in_marker)
        white = self._bits[ids.flat[k], cv.flat[k], cu.flat[k]]
        out.flat[k] = np.where(white, self.albedo_white, self.albedo_black)
        return out


def load_board_truth(boards_toml: str | Path, truth_toml: str | Path) -> BoardTruth:
    """The sim's board: the certified [charuco] layout plus the true deviations."""
    with open(boards_toml, "rb") as f:
        cert = tomllib.load(f)["charuco"]
    with open(truth_toml, "rb") as f:
        true = tomllib.load(f)["charuco"]
    return BoardTruth(
        squares_x=int(cert["squares_x"]),
        squares_y=int(cert["squares_y"]),
        square_mm=float(cert["square_mm"]),
        marker_mm=float(cert["marker_mm"]),
        margin_mm=float(cert["margin_mm"]),
        dictionary=str(cert["dictionary"]),
        pitch_scale_ppm=float(true["pitch_scale_ppm"]),
        bow_mm=float(true["bow_mm"]),
        albedo_white=float(true["albedo_white"]),
        albedo_black=float(true["albedo_black"]),
    )


@dataclass(frozen=True)
class SensorTruth:
    """A sensor as it is: image size (px), optics (intrinsics, distortion), laser planes in S
    (n · p = d, mm), projector origin (mm), photometry at `exposure_us` (see the sensor TOML)."""

    width_px: int
    height_px: int
    optics: Optics
    plane_normals: tuple[tuple[float, float, float], ...]
    plane_offsets_mm: tuple[float, ...]
    laser_origin_mm: tuple[float, float, float]
    laser_sigma_mm: float
    standoff_mm: float
    exposure_us: float
    laser_peak_dn: float
    ring_light_dn: float
    dark_dn: float
    gain_dn_per_e: float
    read_noise_dn: float
    psf_sigma_px: float
    speckle_contrast: float

    @classmethod
    def from_model(cls, model: Any) -> SensorTruth:
        """From a sensor model object with the sensor TOML's sections (read as data only)."""
        c, e = model.camera, model.exposure
        return cls(
            width_px=c.width_px,
            height_px=c.height_px,
            optics=Optics.from_camera(c),
            plane_normals=tuple(tuple(float(x) for x in p.normal) for p in model.lasers),
            plane_offsets_mm=tuple(float(p.offset_mm) for p in model.lasers),
            laser_origin_mm=tuple(model.laser_sheet.origin_mm),
            laser_sigma_mm=model.laser_sheet.sigma_mm,
            standoff_mm=model.working_range.standoff_mm,
            exposure_us=e.exposure_us,
            laser_peak_dn=e.laser_peak_dn,
            ring_light_dn=e.ring_light_dn,
            dark_dn=e.dark_dn,
            gain_dn_per_e=e.gain_dn_per_e,
            read_noise_dn=e.read_noise_dn,
            psf_sigma_px=e.psf_sigma_px,
            speckle_contrast=e.speckle_contrast,
        )

    @property
    def photometry(self) -> Photometry:
        """Its exposure, blur and noise figures for the sim's image formation."""
        return Photometry.from_section(self)

    @property
    def laser_aim_mm(self) -> np.ndarray:
        """Where the two laser planes cross at the standoff depth (S, mm)."""
        n = np.array(self.plane_normals)
        A = np.vstack([n, [0.0, 0.0, 1.0]])
        return np.linalg.solve(A, np.r_[self.plane_offsets_mm, self.standoff_mm])


@dataclass(frozen=True)
class _RayGrid:
    x: np.ndarray  # (H·W,) ideal normalised x of each pixel centre
    y: np.ndarray
    dx_du: np.ndarray  # Jacobian of (x, y) w.r.t. (u, v), per pixel
    dx_dv: np.ndarray
    dy_du: np.ndarray
    dy_dv: np.ndarray


@lru_cache(maxsize=4)
def _ray_grid(sensor: SensorTruth) -> _RayGrid:
    rows, cols = sensor.height_px, sensor.width_px
    v, u = np.mgrid[0:rows, 0:cols].astype(float)
    rays = sensor.optics.pixel_rays(np.column_stack([u.ravel(), v.ravel()]))
    x, y = rays[:, 0].reshape(rows, cols), rays[:, 1].reshape(rows, cols)
    gx_v, gx_u = np.gradient(x)
    gy_v, gy_u = np.gradient(y)
    return _RayGrid(
        *(a.ravel() for a in (x, y, gx_u, gx_v, gy_u, gy_v))  # type: ignore[arg-type]
    )


def _hit_board(
    board: BoardTruth, H_s_b: np.ndarray, x: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where rays (x, y, 1) meet the true board: (x_b, y_b, ray depth t: P_s = t·(x, y, 1));
    t = inf where the ray misses the board's plane or meets it behind the camera."""
    R, T = H_s_b[:3, :3], H_s_b[:3, 3]
    o = -R.T @ T  # camera centre in b
    d0 = R[0, 0] * x + R[1, 0] * y + R[2, 0]  # ray direction in b: R.T @ (x, y, 1)
    d1 = R[0, 1] * x + R[1, 1] * y + R[2, 1]
    d2 = R[0, 2] * x + R[1, 2] * y + R[2, 2]
    ok = d2 * (-o[2]) > 0  # the plane lies ahead along the ray
    dz = np.where(ok, d2, 1.0)
    t = -o[2] / dz
    for _ in range(2):  # the bow is micrometres: each step gains a factor of about 1e-3
        xb, yb = o[0] + t * d0, o[1] + t * d1
        t = (board.height_mm(xb, yb) - o[2]) / dz
    xb, yb = o[0] + t * d0, o[1] + t * d1
    t = np.where(ok & (t > 0), t, np.inf)
    return xb, yb, t


# Per sensor, the scene of its last pose (one entry per sensor: cameras render from threads).
_last_scene: dict[SensorTruth, tuple[tuple[Any, ...], np.ndarray, tuple[np.ndarray, ...]]] = {}
# A pose this close to the kept one sees the same scene: 1e-4 mm and 1e-7 rad move a board point
# at 300 mm by at most 1.3e-4 mm, 0.002 px (ten times below the corner detector's 0.02 px). The
# two frames of one view differ by the world's thermal drift over one image, ~1.5e-6 mm.
_SAME_POSE_MM, _SAME_POSE_RAD = 1e-4, 1e-7


def _scene(
    sensor: SensorTruth, board: BoardTruth, H: np.ndarray, supersample: int
) -> tuple[np.ndarray, ...]:
    """Per pixel: the board's albedo (edges supersampled), the point seen in S (mm), its
    distance and whether the ray meets the board. Each sensor's last scene is kept: the
    ring-light and the laser frame of one view (the same pose) share it; light and noise are
    drawn per frame."""
    key = (board, supersample)
    kept = _last_scene.get(sensor)
    if (
        kept is not None
        and kept[0] == key
        and np.abs(kept[1][:3, 3] - H[:3, 3]).max() < _SAME_POSE_MM
        and np.abs(kept[1][:3, :3] - H[:3, :3]).max() < _SAME_POSE_RAD
    ):
        return kept[2]
    rows, cols = sensor.height_px, sensor.width_px
    g = _ray_grid(sensor)
    xb, yb, t = _hit_board(board, H, g.x, g.y)
    hit = np.isfinite(t)
    albedo = np.where(hit, board.albedo(np.where(hit, xb, 0.0), np.where(hit, yb, 0.0)), 0.0)
    albedo = _supersample_edges(board, H, g, albedo.reshape(rows, cols), supersample)
    tt = np.where(hit, t, 0.0)
    P = np.column_stack([tt * g.x, tt * g.y, tt])
    scene = (albedo.ravel(), P, np.linalg.norm(P, axis=1), hit)
    _last_scene[sensor] = (key, H.copy(), scene)
    return scene


def render_board(
    sensor: SensorTruth,
    board: BoardTruth,
    H_s_b: np.ndarray,
    rng: np.random.Generator,
    *,
    exposure_us: float | None = None,
    laser: bool = False,
    ring: bool = True,
    supersample: int = 34,
    noise: bool = True,
) -> np.ndarray:
    """Image (H×W uint8) of the board at pose H_s_b (b → S, mm) with the lights given."""
    H = np.asarray(H_s_b, dtype=float)
    if H.shape != (4, 4):
        raise ValueError(f"H_s_b: expected a 4×4 transform, got shape {H.shape}")
    rows, cols = sensor.height_px, sensor.width_px
    albedo, P, dist, hit = _scene(sensor, board, H, supersample)
    n_s = H[:3, 2]  # board normal (into the board), in S
    radiance = np.zeros(rows * cols)
    safe = np.where(hit, dist, 1.0)
    if ring:
        cos_view = np.abs(P @ n_s) / safe
        radiance += sensor.ring_light_dn * albedo * cos_view * (sensor.standoff_mm / safe) ** 2
    if laser:
        radiance += _laser(sensor, P, n_s, albedo, hit, rng, noise)
    return expose(radiance.reshape(rows, cols), sensor.photometry, rng, exposure_us, noise)


def _supersample_edges(
    board: BoardTruth,
    H: np.ndarray,
    g: _RayGrid,
    albedo: np.ndarray,
    n: int,
) -> np.ndarray:
    """Replace pixels next to an albedo change by the mean of `n` sub-pixel samples on a
    Fibonacci lattice: every sample has its own column and row offset, so an edge along a pixel
    axis is resolved to 1/n px (an n-point square grid: 1/√n px, the same error on every pixel
    of that edge), and the samples cover the pixel evenly (no noise as from random samples)."""
    if n <= 1:
        return albedo
    edge = cv2.dilate(albedo.astype(np.float32), np.ones((3, 3), np.uint8)) != cv2.erode(
        albedo.astype(np.float32), np.ones((3, 3), np.uint8)
    )
    idx = np.flatnonzero(edge)
    if len(idx) == 0:
        return albedo
    du, dv = _fibonacci_lattice(n)
    x = g.x[idx, None] + g.dx_du[idx, None] * du + g.dx_dv[idx, None] * dv
    y = g.y[idx, None] + g.dy_du[idx, None] * du + g.dy_dv[idx, None] * dv
    xb, yb, t = _hit_board(board, H, x, y)
    hit = np.isfinite(t)
    a = np.where(hit, board.albedo(np.where(hit, xb, 0.0), np.where(hit, yb, 0.0)), 0.0)
    out = albedo.ravel().copy()
    out[idx] = a.mean(axis=1)
    return out.reshape(albedo.shape)


@lru_cache(maxsize=4)
def _fibonacci_lattice(n: int) -> tuple[np.ndarray, np.ndarray]:
    """n sub-pixel offsets in [-0.5, 0.5)²: (i + ½)/n and frac(i·φ⁻¹ + ½/n), i < n."""
    i = np.arange(n)
    return (i + 0.5) / n - 0.5, np.mod(i * 0.6180339887498949 + 0.5 / n, 1.0) - 0.5


def _laser(
    sensor: SensorTruth,
    P: np.ndarray,
    n_s: np.ndarray,
    albedo: np.ndarray,
    hit: np.ndarray,
    rng: np.random.Generator,
    noise: bool,
) -> np.ndarray:
    """Radiance of both laser sheets on the board (DN at the nominal exposure)."""
    out = np.zeros(len(P))
    L = np.array(sensor.laser_origin_mm)
    aim_d2 = float(np.sum((sensor.laser_aim_mm - L) ** 2))
    sigma = sensor.laser_sigma_mm
    for nk, dk in zip(sensor.plane_normals, sensor.plane_offsets_mm, strict=True):
        delta = P @ np.array(nk) - dk
        idx = np.flatnonzero(hit & (np.abs(delta) < 5.0 * sigma))
        if len(idx) == 0:
            continue
        to_l = L - P[idx]
        dl2 = np.einsum("ij,ij->i", to_l, to_l)
        cos_inc = np.abs(to_l @ n_s) / np.sqrt(dl2)
        value = (
            sensor.laser_peak_dn
            * albedo[idx]
            * cos_inc
            * (aim_d2 / dl2)
            * np.exp(-0.5 * (delta[idx] / sigma) ** 2)
        )
        if noise and sensor.speckle_contrast > 0:
            value *= np.maximum(1.0 + sensor.speckle_contrast * rng.standard_normal(len(idx)), 0)
        out[idx] += value
    return out
