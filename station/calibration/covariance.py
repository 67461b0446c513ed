"""Covariances of calibration results, stored in the calibration record (versioned block).

A pose covariance is 6×6 over a right perturbation ξ = (rotation vector, rad; translation, mm)
of H_a_b in its child frame b: H = Ĥ · Exp(ξ), first order (`station.quality.uncertainty.
point_in_w` applies it to points). Rules used here, to first order:

- product H_1 · H_2 · … · H_n with independent right perturbations ξ_i:
  ξ = Σ_i Ad(inv(H_{i+1} ··· H_n)) ξ_i, with Ad(R, t) = [[R, 0], [[t]× R, R]];
- inverse inv(Ĥ · Exp(ξ)) = inv(Ĥ) · Exp(−Ad(Ĥ) ξ);
- a rigid registration P_a ≈ H_a_b · P_b (paper eq. 1-3) with isotropic point noise σ:
  Σ = σ² (Σ_i J_iᵀ J_i)⁻¹, J_i = [−[p_b,i]×, I]; σ from the fit's own residuals,
  σ̂² = Σ r² / (3n − 6) pooled over fits of the same kind (`residual_sigma`).

Method 1 (`method1_covariances`): per measuring posture j the covariance of
H_w_s(j) = H_w_t · H_t_g(j) · H_g_s from the fiducial registration, the posture's nest
registration (σ pooled over the robot's postures), the two mounts on the rod's key the method
takes as equal (`mount_covariance`), and H_g_s = inv(H_a_g) · H_a_k_target ·
inv(H_a_k_sensor) · H_a_s: the sphere-plate registration and the arm's nest registration
(each σ from its residuals pooled over the record's robots: they hold the probing noise of
the centres and whatever else moves one centre against the others: the SMR's seating, the
nests' departure from their certificate, the arm's volumetric error over the target) and the
two key frames by Monte Carlo over their probe points (the record's events), each point moved by the
RMS of its own surface fit. `COVARIANCE_SCHEMA` versions the stored block; a record without
it still loads (the uncertainty then says it lacks the calibration term).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from station.calibration.artefacts import key_frame
from station.calibration.cell import CellData
from station.calibration.errors import CalibrationError
from station.geometry import GeometryError, compose, invert

if TYPE_CHECKING:  # the module imports scipy: loaded on first use
    from station.kinematics.identification import IdentificationResult

COVARIANCE_SCHEMA = 1
KEY_DRAWS = 200


def skew(v: np.ndarray) -> np.ndarray:
    x, y, z = np.asarray(v, float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def adjoint(H: np.ndarray) -> np.ndarray:
    """Ad(H) for ξ = (ω, v): H · Exp(ξ) · inv(H) = Exp(Ad(H) ξ)."""
    R, t = H[:3, :3], H[:3, 3]
    A = np.zeros((6, 6))
    A[:3, :3] = R
    A[3:, 3:] = R
    A[3:, :3] = skew(t) @ R
    return A


def chain_covariance(
    transforms: Sequence[np.ndarray], covs: Sequence[np.ndarray | None]
) -> np.ndarray:
    """Covariance (6×6, right perturbation of the product) of H_1 · … · H_n; None: exact."""
    if len(transforms) != len(covs):
        raise CalibrationError(f"chain: {len(transforms)} transforms, {len(covs)} covariances")
    out = np.zeros((6, 6))
    right = np.eye(4)
    for H, cov in zip(reversed(transforms), reversed(covs), strict=True):
        if cov is not None:
            A = adjoint(invert(right))
            out += A @ np.asarray(cov, float) @ A.T
        right = compose(np.asarray(H, float), right)
    return out


def inverse_covariance(H: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Covariance of inv(H) (right perturbation) from that of H."""
    A = adjoint(np.asarray(H, float))
    return np.asarray(A @ np.asarray(cov, float) @ A.T)


def registration_covariance(points_b: np.ndarray, sigma_mm: float) -> np.ndarray:
    """6×6 covariance of H_a_b fitted to points P_b (child frame b, mm) with isotropic noise
    σ per coordinate on the measured side."""
    P = np.asarray(points_b, float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 3:
        raise CalibrationError(f"registration covariance: need ≥ 3 points (n, 3), got {P.shape}")
    N = np.zeros((6, 6))
    for p in P:
        J = np.hstack([-skew(p), np.eye(3)])
        N += J.T @ J
    try:
        return sigma_mm**2 * np.linalg.inv(N)
    except np.linalg.LinAlgError:
        raise CalibrationError("registration covariance: the points are collinear") from None


def residual_sigma(residual_sets: Iterable[Iterable[float]]) -> float:
    """σ̂ per coordinate (mm) pooled over rigid fits from their per-point 3D residuals:
    σ̂² = Σ r² / Σ (3n − 6)."""
    ss, dof = 0.0, 0
    for res in residual_sets:
        r = np.asarray(list(res), float)
        ss += float(np.sum(r**2))
        dof += 3 * len(r) - 6
    if dof <= 0:
        raise CalibrationError("residual sigma: no fit with more than two points")
    return float(np.sqrt(ss / dof))


def pose_log(H_ref: np.ndarray, H: np.ndarray) -> np.ndarray:
    """ξ with H = H_ref · Exp(ξ) (rotation vector rad, translation mm; first order)."""
    from scipy.spatial.transform import Rotation

    D = compose(invert(H_ref), H)
    return np.concatenate([Rotation.from_matrix(D[:3, :3]).as_rotvec(), D[:3, 3]])


def key_frame_covariance(
    runs: Mapping[str, np.ndarray], probe_radius_mm: float, sigma_mm: float, draws: int, seed: int
) -> np.ndarray:
    """Covariance of a key frame H_a_k by Monte Carlo: every probe point moved by N(0, σ²) per
    coordinate, the frame rebuilt (`key_frame`) `draws` times."""
    rng = np.random.default_rng(seed)
    parts = [np.asarray(runs[s], float) for s in ("face", "pin", "keyway_left", "keyway_right")]

    def frame(face: np.ndarray, pin: np.ndarray, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        return key_frame(face, pin, left, right, probe_radius_mm, max_x_uncertainty_deg=90.0).H_a_k

    H0 = frame(*parts)
    xi = []
    for _ in range(draws):
        moved = [P + rng.normal(0.0, sigma_mm, P.shape) for P in parts]
        try:
            H = frame(*moved)
        except (CalibrationError, GeometryError):
            continue
        xi.append(pose_log(H0, H))
    if len(xi) < draws // 2:
        raise CalibrationError(f"key frame covariance: only {len(xi)} of {draws} draws fitted")
    return np.cov(np.array(xi).T)


def _events(record: Mapping[str, Any], kind: str, prefix: str) -> list[dict[str, Any]]:
    return [
        e
        for e in record.get("events", [])
        if e.get("kind") == kind and str(e.get("step", "")).startswith(prefix)
    ]


def _key_covariance(record: Mapping[str, Any], robot: str, owner: str, seed: int) -> np.ndarray:
    step = f"{robot}.key_{owner}"
    runs: dict[str, np.ndarray] = {}
    radius = None
    for e in _events(record, "arm", step + "."):
        runs[e["step"].rsplit(".", 1)[1]] = np.array(e["points_mm"])  # the last attempt wins
        radius = float(e["probe_radius_mm"])
    fits = [e for e in _events(record, "result", step) if e["step"] == step]
    if radius is None or len(runs) < 4 or not fits:
        raise CalibrationError(f"{step}: the record's events lack the probe runs of the key")
    sigma = max(float(fits[-1]["face_rms_mm"]), float(fits[-1]["pin_rms_mm"]))
    return key_frame_covariance(runs, radius, sigma, KEY_DRAWS, seed)


def _matrix(cov: np.ndarray) -> list[list[float]]:
    sym = 0.5 * (cov + cov.T)
    rows: list[list[float]] = sym.tolist()
    return rows


def fiducial_covariance(
    H_w_t: np.ndarray, residuals_mm: Mapping[str, float], cell: CellData
) -> np.ndarray:
    """6×6 covariance of H_w_t (frame T) from the fiducial registration and its residuals."""
    fid_w = cell.artefacts.fixture.fiducials()
    names = sorted(residuals_mm)
    H = np.asarray(H_w_t, float)
    P_t = (np.array([fid_w[n] for n in names]) - H[:3, 3]) @ H[:3, :3]
    return registration_covariance(P_t, residual_sigma([[residuals_mm[n] for n in names]]))


def sensor_on_target_pieces(
    record: Mapping[str, Any], cell: CellData, robot: str, sigma_plate_mm: float, seed: int
) -> dict[str, Any]:
    """The 6×6 covariances (each in its child frame) of the four bench measurements of
    `robot`'s H_g_s: `H_a_s` (sphere plate, σ `sigma_plate_mm`), `H_a_k_sensor` and
    `H_a_k_target` (key frames, Monte Carlo; seeds `seed`, `seed + 1`), `H_a_g` (the arm's
    nests, σ from their registration residuals pooled over the record's robots), and
    `sigma_arm_nests_mm`."""
    if "arm_nest_residuals_mm" not in record["robots"][robot]:
        raise CalibrationError(f"{robot}: the record lacks the arm's nest residuals")
    sensed = _events(record, "sensor", f"{robot}.plate.sensor")
    if not sensed:
        raise CalibrationError(f"{robot}.plate.sensor: the record's events lack the spheres")
    centres_s = sensed[-1]["centres_s_mm"]
    P_s = np.array([centres_s[n] for n in sorted(centres_s)])
    sigma_arm_nests = residual_sigma(
        r["arm_nest_residuals_mm"].values() for r in record["robots"].values()
    )
    nests_g = cell.artefacts.target.nests()
    return {
        "H_a_s": registration_covariance(P_s, sigma_plate_mm),
        "H_a_k_sensor": _key_covariance(record, robot, "sensor", seed=seed),
        "H_a_g": registration_covariance(np.array(list(nests_g.values())), sigma_arm_nests),
        "H_a_k_target": _key_covariance(record, robot, "target", seed=seed + 1),
        "sigma_arm_nests_mm": sigma_arm_nests,
    }


def sensor_on_target_covariance(
    robot_record: Mapping[str, Any], pieces: Mapping[str, Any], only: str | None = None
) -> np.ndarray:
    """6×6 covariance (frame S) of H_g_s = inv(H_a_g) · H_a_k_target · inv(H_a_k_sensor) ·
    H_a_s from its pieces (`sensor_on_target_pieces`); `only`: that piece's share alone."""
    r = robot_record
    H_a_g, H_a_s = np.array(r["H_a_g"]), np.array(r["H_a_s"])
    H_a_k_t, H_a_k_s = np.array(r["H_a_k_target"]), np.array(r["H_a_k_sensor"])
    covs: dict[str, np.ndarray | None] = {
        "H_a_g": inverse_covariance(H_a_g, pieces["H_a_g"]),
        "H_a_k_target": pieces["H_a_k_target"],
        "H_a_k_sensor": inverse_covariance(H_a_k_s, pieces["H_a_k_sensor"]),
        "H_a_s": pieces["H_a_s"],
    }
    if only is not None:
        covs = {n: (c if n == only else None) for n, c in covs.items()}
    return chain_covariance(
        [invert(H_a_g), H_a_k_t, invert(H_a_k_s), H_a_s],
        [covs["H_a_g"], covs["H_a_k_target"], covs["H_a_k_sensor"], covs["H_a_s"]],
    )


def target_nests_covariance(
    robot_record: Mapping[str, Any], cell: CellData
) -> tuple[np.ndarray, float]:
    """(6×6 covariance of each posture's H_t_g in frame G, σ per coordinate in mm) from the
    tracker's nest registrations, σ pooled over the robot's postures."""
    postures = robot_record["postures"]
    sigma = residual_sigma(p["nest_residuals_mm"].values() for p in postures.values())
    nests_g = cell.artefacts.target.nests()
    P_g = np.array([nests_g[n] for n in sorted(nests_g)])
    return registration_covariance(P_g, sigma), sigma


def mount_covariance(H_k_s: np.ndarray, cell: CellData) -> np.ndarray:
    """6×6 covariance (frame S) of the two mounts on the rod's key that method 1 assumes equal
    (the target's during the calibration, the sensor's after it): twice the key interface's
    stated repeatability (`config/artefacts.toml` [key]) at the key's origin, carried to S;
    zero when the artefacts file states none."""
    key = cell.artefacts.key
    if key is None:
        return np.zeros((6, 6))
    rot = np.radians(key.mount_repeatability_deg) ** 2
    C_k = 2.0 * np.diag([rot] * 3 + [key.mount_repeatability_mm**2] * 3)
    A = adjoint(invert(np.asarray(H_k_s, float)))
    return np.asarray(A @ C_k @ A.T)


def method1_covariances(record: Mapping[str, Any], cell: CellData) -> dict[str, Any]:
    """The covariance block of a method-1 record: per robot the 6×6 of H_w_s(j) for each
    posture (frame S) and the σ used; raises CalibrationError when the record lacks a part."""
    robots = record["robots"]
    fid_res = record["fiducial_residuals_mm"]
    H_w_t = np.array(record["H_w_t"])
    sigma_fid = residual_sigma([fid_res.values()])
    cov_w_t = fiducial_covariance(H_w_t, fid_res, cell)
    sigma_plate = residual_sigma(r["plate_residuals_mm"].values() for r in robots.values())
    out: dict[str, Any] = {
        "schema": COVARIANCE_SCHEMA,
        "frame": "S",
        "perturbation": "H_w_s · Exp(ξ), ξ = (rotation vector rad, translation mm)",
        "sigma_fiducials_mm": sigma_fid,
        "sigma_plate_mm": sigma_plate,
        "robots": {},
    }
    for k, (robot, r) in enumerate(sorted(robots.items())):
        pieces = sensor_on_target_pieces(record, cell, robot, sigma_plate, seed=2 * k)
        cov_g_s = sensor_on_target_covariance(r, pieces)
        sigma_arm_nests = pieces["sigma_arm_nests_mm"]
        postures = r["postures"]
        cov_t_g, sigma_nests = target_nests_covariance(r, cell)
        H_g_s = np.array(r["H_g_s"])
        cov_mount = mount_covariance(np.array(r["H_k_s"]), cell)
        per_posture = {}
        for name, p in postures.items():
            cov = chain_covariance(
                [H_w_t, np.array(p["H_t_g"]), H_g_s], [cov_w_t, cov_t_g, cov_g_s]
            )
            per_posture[name] = _matrix(cov + cov_mount)
        out["robots"][robot] = {
            "H_g_s": _matrix(cov_g_s),
            "sigma_nests_mm": sigma_nests,
            "sigma_arm_nests_mm": sigma_arm_nests,
            "postures": per_posture,
        }
    return out


def handeye_covariance(
    estimates: Sequence[np.ndarray], mean: np.ndarray, about_mm: np.ndarray
) -> np.ndarray:
    """Covariance (frame S) of a hand-eye H_f_s averaged over K placements: the per-axis sample
    variance over K of the K estimates about the mean, taken in a frame at `about_mm` (S, the
    working point, where rotation and translation errors are least correlated; diagonal
    there: K is a few), carried back to the origin of S."""
    if len(estimates) < 2:
        raise CalibrationError("hand-eye covariance: needs at least two placements")
    T = np.eye(4)
    T[:3, 3] = np.asarray(about_mm, float)
    xi = np.array([pose_log(compose(mean, T), compose(H, T)) for H in estimates])
    A = adjoint(T)
    return np.asarray(A @ np.diag(np.var(xi, axis=0, ddof=1) / len(estimates)) @ A.T)


def method2c_covariance(
    ident: IdentificationResult,
    H_f_s: np.ndarray,
    handeye_estimates: Sequence[np.ndarray],
    working_point_s_mm: np.ndarray,
    tracker_std_mm: Sequence[float],
) -> dict[str, Any]:
    """The covariance block of a method-2c calibration (`Method2Calibration.covariance`):

    - `parameters` / `matrix`: the identification's parameter covariance (internal units,
      `station.kinematics.identification.point_jacobian`), the SMR offset left out (it is not
      in the measuring chain; leaving rows and columns out is the marginal);
    - `handeye_s`: the hand-eye's (`handeye_covariance` about the working point);
    - `model_error_mm`: per coordinate, what the campaign's residual σ̂ holds beyond the
      tracker's own noise (median σ it reported per shot): √(σ̂² − σ_tracker²), the pose error
      the identified model does not explain (unmodelled terms, the encoders' unseen share of
      the repeatability), taken to recur at any pose with that σ;
    - `fiducials_w_t` is added by the procedure (`fiducial_covariance`).
    """
    keep = [i for i, n in enumerate(ident.parameters) if not n.startswith("smr.")]
    sigma_t = float(np.median(tracker_std_mm)) if len(tracker_std_mm) else 0.0
    model_error = float(np.sqrt(max(ident.sigma_fit_mm**2 - sigma_t**2, 0.0)))
    return {
        "schema": COVARIANCE_SCHEMA,
        "parameters": [ident.parameters[i] for i in keep],
        "units": "rad, mm, µrad per N·m (angles, lengths, compliances)",
        "matrix": _matrix(ident.covariance[np.ix_(keep, keep)]),
        "sigma_fit_mm": ident.sigma_fit_mm,
        "sigma_tracker_mm": sigma_t,
        "model_error_mm": model_error,
        "handeye_s": _matrix(handeye_covariance(handeye_estimates, H_f_s, working_point_s_mm)),
        "handeye_placements": len(handeye_estimates),
    }
