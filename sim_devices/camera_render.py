"""Sensor image renderer: what the line-cross sensor sees of a scene given in its frame S (mm).

Pure functions of the scene; the simulated world passes true poses. Per pixel, the ray of the
distorted pixel centre (the sim's own optics, `sim_devices.optics`, from the sensor file's
intrinsics and distortion; never the station's vision code) meets the scene: a sheet
with a through hole and a dark background behind it, a plane (surface point), or spheres in front
of an optional plate. Radiance (DN at the nominal exposure):

- ring light at the lens (lights the hole edge and the hole's wall): `ring_light_dn` · albedo
  · cos(normal, to camera) · (standoff / distance)²;
- the two laser sheets from `laser_sheet.origin_mm`: Gaussian profile exp(-δ²/2σ²) of the distance
  δ to each plane, Lambertian cos(incidence) · (aim distance / distance to projector)², a Phong
  specular lobe toward the camera, multiplicative speckle, and shadows (a sphere shadows the plate
  and the other spheres; the sheet blocks the laser except through the hole).

Edges (hole rim, sphere silhouettes) are anti-aliased by analytic coverage: the signed distance to
the edge, in pixels from its local image gradient, gives a linear coverage ramp over one pixel
(exact for a straight edge along a pixel axis, symmetric about the true edge otherwise). Then a
Gaussian lens blur, shot and read noise, black level, rounding and saturation at 255.

Not modelled: burrs and rounded hole edges, inter-reflections, lens vignetting.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from sim_devices.exposure import Photometry, expose
from sim_devices.optics import Optics
from station.geometry import check_transform
from station.vision.sensor import SensorModel

# Laser profile evaluated out to this many sigma from each plane (exp(-4.5²/2) ≈ 4e-5).
_LASER_BAND_SIGMA = 4.5
# Which of the given surface points (M×3, mm in S) the laser light reaches.
LitTest = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Material:
    """Surface reflectance: Lambertian `albedo` (0..1) plus a Phong lobe for the laser light.

    `specular` is the lobe's peak relative to a white Lambertian surface; `shininess` its exponent.
    """

    albedo: float
    specular: float = 0.0
    shininess: float = 30.0


# Bare/galvanised body steel: grey, with a noticeable sheen.
SHEET_STEEL = Material(albedo=0.55, specular=0.5, shininess=40.0)
# What is seen through a hole: the inside of the body, far and dull.
CAVITY = Material(albedo=0.25)
# Matte ceramic calibration sphere.
CERAMIC = Material(albedo=0.8)
# Black anodised sphere plate.
ANODISED = Material(albedo=0.04)


@dataclass(frozen=True)
class _Grid:
    """Per-pixel ray data of one camera, flattened row-major (float32 unless stated)."""

    x: np.ndarray  # ray x (normalised image coordinate)
    y: np.ndarray  # ray y
    norm: np.ndarray  # |(x, y, 1)|
    laser_dot: np.ndarray  # 2×(H·W): n_k · (x, y, 1) for each laser plane


@lru_cache(maxsize=4)
def _rays(sensor: SensorModel) -> _Grid:
    """Rays of every pixel centre, once per sensor model (the undistortion is the slow part)."""
    rows, cols = sensor.image_shape
    u, v = np.meshgrid(np.arange(cols, dtype=np.float64), np.arange(rows, dtype=np.float64))
    rays = Optics.from_camera(sensor.camera).pixel_rays(np.column_stack([u.ravel(), v.ravel()]))
    return _Grid(
        x=rays[:, 0].astype(np.float32),
        y=rays[:, 1].astype(np.float32),
        norm=np.linalg.norm(rays, axis=1).astype(np.float32),
        laser_dot=np.ascontiguousarray((rays @ sensor.plane_normals.T).T.astype(np.float32)),
    )


def prepare(sensor: SensorModel) -> None:
    """Compute the sensor's pixel-ray grid now (about a second of CPU per sensor model), so that
    the first image a camera serves is not late by it."""
    _rays(sensor)


def render_hole(
    sensor: SensorModel,
    H_s_h: np.ndarray,
    diameter_mm: float,
    rng: np.random.Generator,
    *,
    exposure_us: float | None = None,
    ring_light_scale: float = 1.0,
    laser_scale: float = 1.0,
    sheet: Material = SHEET_STEEL,
    sheet_thickness_mm: float = 0.8,
    cavity: Material = CAVITY,
    cavity_depth_mm: float = 60.0,
    noise: bool = True,
) -> np.ndarray:
    """Image (H×W uint8) of a flat sheet with a round through hole (a cylinder of the diameter).

    Frame h: hole centre on the front face at the origin, front face in the plane z_h = 0, +z_h
    the sheet normal on the sensor's side, back face at z_h = -sheet_thickness_mm. Under tilt the
    camera sees part of the hole's wall. Behind the sheet (z_h = -cavity_depth_mm) a dull
    surface fills the rest of the hole.
    """
    if not diameter_mm > 0:
        raise ValueError(f"diameter_mm must be positive, got {diameter_mm!r}")
    if not 0 <= sheet_thickness_mm < cavity_depth_mm:
        raise ValueError(
            f"need 0 ≤ sheet_thickness_mm < cavity_depth_mm, got {sheet_thickness_mm!r}, "
            f"{cavity_depth_mm!r}"
        )
    n, p0 = _facing_plane(H_s_h, "H_s_h")
    g = _rays(sensor)
    rows, cols = sensor.image_shape
    radius = 0.5 * diameter_mm
    front = _plane_layer(g, n, p0, sheet)
    image = _shade(sensor, front, ring_light_scale, laser_scale, rng, noise)
    # Radial distance from the hole axis on the front face (mm); the hole and a margin of a few
    # pixels around its rim are rendered in a window, the rest is plain sheet.
    q = [front.P[i] - np.float32(p0[i]) for i in range(3)]
    rho = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
    near = np.flatnonzero(rho < np.float32(radius + 0.5))
    if len(near) == 0:
        return _expose(sensor, image, rng, exposure_us, noise)
    r_idx, c_idx = np.divmod(near, cols)
    r0, r1 = max(r_idx.min() - 3, 0), min(r_idx.max() + 4, rows)
    c0, c1 = max(c_idx.min() - 3, 0), min(c_idx.max() + 4, cols)
    shape = (r1 - r0, c1 - c0)
    win = (np.arange(r0, r1)[:, None] * cols + np.arange(c0, c1)[None, :]).ravel()
    metal = _coverage(rho[win] - np.float32(radius), shape)  # front face vs opening

    # Through the opening: the wall of the hole, or the cavity seen past the back rim.
    R_hs = H_s_h[:3, :3].T
    rays = np.column_stack([g.x[win], g.y[win], np.ones(len(win), np.float32)]).astype(float)
    d_h = rays @ R_hs.T  # ray directions in h (z_h < 0: into the sheet)
    q_f = (np.column_stack([front.P[i][win] for i in range(3)]) - p0) @ R_hs.T
    q_f[:, 2] = 0.0
    lam_back = -sheet_thickness_mm / np.minimum(d_h[:, 2], -1e-9)
    q_b = q_f + lam_back[:, None] * d_h
    see_through = _coverage((radius - np.hypot(q_b[:, 0], q_b[:, 1])).astype(np.float32), shape)
    a, b = q_f[:, :2], d_h[:, :2]
    ab, bb = np.einsum("ij,ij->i", a, b), np.einsum("ij,ij->i", b, b)
    disc = np.maximum(ab * ab - bb * (np.einsum("ij,ij->i", a, a) - radius**2), 0.0)
    lam_wall = np.clip((-ab + np.sqrt(disc)) / np.maximum(bb, 1e-12), 0.0, lam_back)
    q_w = q_f + lam_wall[:, None] * d_h
    N_w = np.column_stack([-q_w[:, 0], -q_w[:, 1], np.zeros(len(q_w))]) / radius
    P_w = q_w @ R_hs + p0
    wall = _Layer(P=[P_w[:, i] for i in range(3)], N=N_w @ R_hs, material=sheet)
    cavity_layer = _plane_layer(g, n, p0 - cavity_depth_mm * n, cavity, win)

    def through_hole(P: np.ndarray) -> np.ndarray:
        # The laser reaches the cavity only through the hole: where does L→P cross the sheet?
        L = np.asarray(sensor.laser_sheet.origin_mm)
        D = P - L
        t = ((p0 - L) @ n) / (D @ n)
        X = L + t[:, None] * D
        return np.linalg.norm(X - p0, axis=1) < radius

    behind = _shade(sensor, cavity_layer, ring_light_scale, laser_scale, rng, noise, through_hole)
    inside = _shade(sensor, wall, ring_light_scale, laser_scale, rng, noise)
    # Pixel shares: front face, cavity (open and past the back rim), the wall in between.
    past = np.minimum(see_through, 1.0 - metal)
    image[win] = metal * image[win] + past * behind + (1.0 - metal - past) * inside
    return _expose(sensor, image, rng, exposure_us, noise)


def render_surface(
    sensor: SensorModel,
    H_s_p: np.ndarray,
    rng: np.random.Generator,
    *,
    exposure_us: float | None = None,
    ring_light_scale: float = 1.0,
    laser_scale: float = 1.0,
    material: Material = SHEET_STEEL,
    noise: bool = True,
) -> np.ndarray:
    """Image (H×W uint8) of a flat surface: the plane z_p = 0, +z_p its normal toward the sensor."""
    n, p0 = _facing_plane(H_s_p, "H_s_p")
    layer = _plane_layer(_rays(sensor), n, p0, material)
    radiance = _shade(sensor, layer, ring_light_scale, laser_scale, rng, noise)
    return _expose(sensor, radiance, rng, exposure_us, noise)


def render_spheres(
    sensor: SensorModel,
    centres_s_mm: np.ndarray,
    radii_mm: np.ndarray | float,
    rng: np.random.Generator,
    *,
    H_s_plate: np.ndarray | None = None,
    exposure_us: float | None = None,
    ring_light_scale: float = 1.0,
    laser_scale: float = 1.0,
    sphere: Material = CERAMIC,
    plate: Material = ANODISED,
    noise: bool = True,
) -> np.ndarray:
    """Image (H×W uint8) of spheres (centres N×3 in S, radii N or one value, mm).

    `H_s_plate`: optional plate, the plane z = 0 of that frame with +z toward the sensor; without
    it the spheres hang in a black void.
    """
    C = np.asarray(centres_s_mm, dtype=np.float64).reshape(-1, 3)
    R = np.broadcast_to(np.asarray(radii_mm, dtype=np.float64), (len(C),)).copy()
    if len(C) == 0 or np.any(~(R > 0)):
        raise ValueError("render_spheres: need ≥ 1 sphere with positive radius")
    dist = np.linalg.norm(C, axis=1)
    if np.any(dist <= R + 1.0):
        raise ValueError("render_spheres: the camera is inside or touching a sphere")
    g = _rays(sensor)
    rows, cols = sensor.image_shape
    L = np.asarray(sensor.laser_sheet.origin_mm)

    def unshadowed(P: np.ndarray, skip: int | None = None) -> np.ndarray:
        ok = np.ones(len(P), dtype=bool)
        for j in range(len(C)):
            if j != skip:
                ok &= ~_segment_hits_sphere(L, P, C[j], R[j])
        return ok

    if H_s_plate is None:
        image = np.zeros(rows * cols, dtype=np.float32)
    else:
        n, p0 = _facing_plane(H_s_plate, "H_s_plate")
        layer = _plane_layer(g, n, p0, plate)
        image = _shade(sensor, layer, ring_light_scale, laser_scale, rng, noise, lit=unshadowed)
    image = image.reshape(rows, cols)

    uv_box = _sphere_boxes(sensor, C, R)
    for i in np.argsort(-dist):  # far to near: painter's algorithm with coverage
        if uv_box[i] is None:
            continue
        c0, c1, r0, r1 = uv_box[i]
        idx = (np.arange(r0, r1)[:, None] * cols + np.arange(c0, c1)[None, :]).ravel()
        x, y, norm = g.x[idx].astype(np.float64), g.y[idx].astype(np.float64), g.norm[idx]
        dirs = np.column_stack([x, y, np.ones_like(x)]) / norm[:, None]
        c_hat = C[i] / dist[i]
        # Inside the silhouette cone: angle to the centre below asin(R/|c|).
        cos_a = np.clip(dirs @ c_hat, -1.0, 1.0)
        edge_rad = np.arcsin(R[i] / dist[i]) - np.arccos(cos_a)
        cov = _coverage(edge_rad.astype(np.float32), (r1 - r0, c1 - c0)).ravel()
        b = dirs @ C[i]
        disc = np.maximum(b * b - (dist[i] ** 2 - R[i] ** 2), 0.0)
        t = b - np.sqrt(disc)
        P = dirs * t[:, None]
        N = (P - C[i]) / R[i]
        layer = _Layer(P=[P[:, k] for k in range(3)], N=N, material=sphere)

        def lit(Q: np.ndarray, i: int = i) -> np.ndarray:
            facing = np.einsum("ij,ij->i", Q - C[i], L - Q) > 0
            return facing & unshadowed(Q, skip=i)

        radiance = _shade(sensor, layer, ring_light_scale, laser_scale, rng, noise, lit=lit)
        window = image[r0:r1, c0:c1]
        window[:] = (cov * radiance + (1.0 - cov) * window.ravel()).reshape(window.shape)
    return _expose(sensor, image, rng, exposure_us, noise)


@dataclass
class _Layer:
    """A surface seen by a set of pixels: points P (3 flat arrays, mm), normals N, material."""

    P: list[np.ndarray]
    N: np.ndarray  # (3,) for a plane, (M, 3) for a curved surface
    material: Material
    # For a plane: ray depths t, |ray| and, per laser, n_k · ray of its pixels, so that the
    # distance is t·|ray| and the offset from laser plane k is t·(n_k · ray) - d_k.
    t: np.ndarray | None = None
    ray_norm: np.ndarray | None = None
    laser_dot: np.ndarray | None = None


def _facing_plane(H_s_x: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Normal (+z of the frame) and origin of a plane frame, checked to face the camera."""
    H = check_transform(H_s_x, name)
    n, p0 = H[:3, 2].copy(), H[:3, 3].copy()
    if n @ p0 >= 0:
        raise ValueError(f"{name}: the plane's +z normal points away from the sensor (n·p0 ≥ 0)")
    return n, p0


def _plane_layer(
    g: _Grid, n: np.ndarray, p0: np.ndarray, material: Material, idx: np.ndarray | None = None
) -> _Layer:
    """The plane n·p = n·p0 hit by the rays of all pixels (or of the flat pixel indices `idx`).

    Rays that miss it (parallel or behind the camera) are pushed 1e9 mm away.
    """
    x, y = (g.x, g.y) if idx is None else (g.x[idx], g.y[idx])
    norm = g.norm if idx is None else g.norm[idx]
    dots = g.laser_dot if idx is None else g.laser_dot[:, idx]
    c = np.float32(n @ p0)
    denom = np.float32(n[0]) * x + np.float32(n[1]) * y + np.float32(n[2])
    t = np.where(denom < -1e-6, c / np.minimum(denom, np.float32(-1e-6)), np.float32(1e9))
    return _Layer(P=[t * x, t * y, t], N=n, material=material, t=t, ray_norm=norm, laser_dot=dots)


def _shade(
    sensor: SensorModel,
    layer: _Layer,
    ring_light_scale: float,
    laser_scale: float,
    rng: np.random.Generator,
    noise: bool,
    lit: LitTest | None = None,
) -> np.ndarray:
    """Radiance (DN at nominal exposure, flat float32) of a layer: ring light plus both lasers.

    `lit(points)` says which surface points the laser reaches (shadows); None: all facing it.
    """
    P = layer.P
    m = layer.material
    if layer.t is not None:
        dist = layer.t * layer.ray_norm
        dist2 = dist * dist
    else:
        dist2 = P[0] * P[0] + P[1] * P[1] + P[2] * P[2]
        dist = np.sqrt(dist2)
    N = layer.N
    if N.ndim == 1:  # a plane: n·p is the same for all its points
        n_dot_p = np.float32(N @ [P[0][0], P[1][0], P[2][0]])
    else:
        n_dot_p = np.einsum("ij,ij->i", N, np.column_stack(P)).astype(np.float32)
    standoff = sensor.working_range.standoff_mm
    ring = np.float32(sensor.exposure.ring_light_dn * ring_light_scale * m.albedo * standoff**2)
    radiance = ring * np.maximum(-n_dot_p / dist, np.float32(0.0)) / dist2
    if laser_scale > 0 and sensor.exposure.laser_peak_dn > 0:
        _add_lasers(sensor, layer, radiance, dist, laser_scale, rng, noise, lit)
    return radiance


def _add_lasers(
    sensor: SensorModel,
    layer: _Layer,
    radiance: np.ndarray,
    dist: np.ndarray,
    laser_scale: float,
    rng: np.random.Generator,
    noise: bool,
    lit: LitTest | None,
) -> None:
    """Add both laser sheets to `radiance` (in place) where the layer lies within the sheets."""
    P = layer.P
    m = layer.material
    sigma = sensor.laser_sheet.sigma_mm
    L = np.asarray(sensor.laser_sheet.origin_mm)
    aim, _ = sensor.laser_axis
    aim_dist2 = float(np.sum((aim - L) ** 2))
    peak = sensor.exposure.laser_peak_dn * laser_scale
    for k in range(2):
        dk = np.float32(sensor.plane_offsets_mm[k])
        if layer.laser_dot is not None:
            delta = layer.t * layer.laser_dot[k] - dk
        else:
            nk = sensor.plane_normals[k].astype(np.float32)
            delta = nk[0] * P[0] + nk[1] * P[1] + nk[2] * P[2] - dk
        idx = np.flatnonzero(np.abs(delta) < _LASER_BAND_SIGMA * sigma)
        if len(idx) == 0:
            continue
        Q = np.column_stack([P[0][idx], P[1][idx], P[2][idx]]).astype(np.float64)
        Nq = np.broadcast_to(layer.N, Q.shape) if layer.N.ndim == 1 else layer.N[idx]
        to_l = L - Q
        dl = np.linalg.norm(to_l, axis=1)
        to_l /= dl[:, None]
        cos_inc = np.einsum("ij,ij->i", Nq, to_l)
        ok = cos_inc > 0
        if lit is not None:
            ok &= lit(Q)
        # Phong lobe: mirror direction of the incoming laser light against the view direction.
        mirror = 2.0 * cos_inc[:, None] * Nq - to_l
        to_cam = -Q / dist[idx][:, None]
        lobe = np.maximum(np.einsum("ij,ij->i", mirror, to_cam), 0.0) ** m.shininess
        d = delta[idx].astype(np.float64)
        value = (
            peak
            * (m.albedo * np.maximum(cos_inc, 0.0) + m.specular * lobe)
            * (aim_dist2 / dl**2)
            * np.exp(-0.5 * (d / sigma) ** 2)
        )
        if noise and sensor.exposure.speckle_contrast > 0:
            value *= np.maximum(
                1.0 + sensor.exposure.speckle_contrast * rng.standard_normal(len(idx)), 0.0
            )
        radiance[idx] += np.where(ok, value, 0.0).astype(np.float32)


def _coverage(signed: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Coverage (0..1) of a pixel by the positive side of a smooth edge given as a field.

    The signed field (any unit, flat or 2D) is converted to pixels by its local image gradient.
    """
    f = signed.reshape(shape)
    gy, gx = np.gradient(f)
    grad = np.sqrt(gx * gx + gy * gy)
    px = f / np.maximum(grad, np.float32(1e-12))
    return np.clip(0.5 + px, 0.0, 1.0).astype(np.float32).ravel()


def _segment_hits_sphere(L: np.ndarray, P: np.ndarray, c: np.ndarray, r: float) -> np.ndarray:
    """For each point in P (M×3): does the segment L→P pass through the sphere (c, r)?"""
    D = P - L
    s = np.clip(((c - L) @ D.T) / np.einsum("ij,ij->i", D, D), 0.0, 1.0)
    closest = L + s[:, None] * D
    return np.linalg.norm(closest - c, axis=1) < r


def _sphere_boxes(
    sensor: SensorModel, C: np.ndarray, R: np.ndarray
) -> list[tuple[int, int, int, int] | None]:
    """Pixel window (col0, col1, row0, row1) holding each sphere's silhouette plus a margin."""
    rows, cols = sensor.image_shape
    boxes: list[tuple[int, int, int, int] | None] = []
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    for c, r in zip(C, R, strict=True):
        if c[2] <= r:
            boxes.append(None)
            continue
        # Silhouette circle of the sphere seen from the origin, slightly enlarged.
        d = np.linalg.norm(c)
        z = c / d
        u = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(z, u)
        rr = 1.1 * r * d / np.sqrt(d * d - r * r)
        ring = c + rr * (np.outer(np.cos(ang), u) + np.outer(np.sin(ang), v))
        uv = Optics.from_camera(sensor.camera).project(ring)
        c0, r0 = np.floor(uv.min(axis=0)).astype(int) - 3
        c1, r1 = np.ceil(uv.max(axis=0)).astype(int) + 4
        c0, c1 = max(c0, 0), min(c1, cols)
        r0, r1 = max(r0, 0), min(r1, rows)
        boxes.append((c0, c1, r0, r1) if c1 - c0 > 2 and r1 - r0 > 2 else None)
    return boxes


def _expose(
    sensor: SensorModel,
    radiance: np.ndarray,
    rng: np.random.Generator,
    exposure_us: float | None,
    noise: bool,
) -> np.ndarray:
    """The image of a radiance array (any shape of H·W values) by the sim's one image formation
    (sim_devices/exposure.py) with the sensor file's photometry."""
    photometry = Photometry.from_section(sensor.exposure)
    return expose(radiance.reshape(sensor.image_shape), photometry, rng, exposure_us, noise)
