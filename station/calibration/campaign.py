"""Method 2c pose campaign: N robot poses for the tracker that excite every identifiable parameter.

Candidates are drawn uniformly within the joint limits (less a margin, the wrist — joint 5 —
kept out of its singularity), or, for a local campaign, within ±spread of given postures (the
measuring postures: the identified model then fits best where the robot measures; on the
simulated cell: less than half the 2c feature error of a global one), and kept when the
nominal flange origin lies in a box in front of the robot (base frame). From them, poses are
chosen greedily for D-optimality: each step adds the pose that most raises log det(JᵀJ) of the
identification Jacobian J (SMR position per pose against the identifiable parameters of
`station.kinematics.select_parameters`, columns scaled by their RMS over the candidates). The
figure reported is the condition number σ_max/σ_min of J with unit-norm columns, the same figure
`station.kinematics.identify` checks. Collision checks are out of scope: the box keeps the
flange in a sensible region, the cell layout must still be checked.

Parameter layout (as `select_parameters` indexes it): base (tx, ty, tz, rx, ry, rz), SMR offset
(x, y, z), then per joint (theta_offset, d, a, alpha, beta), then per joint the gravity
compliance (µrad per N·m).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from station.calibration.errors import CalibrationError
from station.kinematics import RobotModel, fk_batch

_JOINT_FIELDS = ("theta_offset_rad", "d_mm", "a_mm", "alpha_rad", "beta_rad")
_FD_STEP = 1e-6  # rad or mm: central differences of the joint parameters


@dataclass(frozen=True)
class WorkspaceBox:
    """Where campaign poses may put the flange origin (base frame, mm) and joint margins (deg)."""

    x_mm: tuple[float, float] = (600.0, 2000.0)
    y_mm: tuple[float, float] = (-1200.0, 1200.0)
    z_mm: tuple[float, float] = (-400.0, 1600.0)
    joint_margin_deg: float = 10.0
    min_wrist_bend_deg: float = 15.0

    def __post_init__(self) -> None:
        for name in ("x_mm", "y_mm", "z_mm"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise CalibrationError(f"workspace box: {name} must be (low, high), got {lo, hi}")


@dataclass(frozen=True)
class PoseCampaign:
    """Chosen poses (model and controller joints, rad) and how well they condition the fit."""

    q_rad: np.ndarray
    q_ctrl_rad: np.ndarray
    condition_number: float
    parameters: int
    candidates: int
    box: WorkspaceBox

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: controller joints in degrees (what the robot is commanded)."""
        return {
            "poses": len(self.q_rad),
            "joints_ctrl_deg": np.degrees(self.q_ctrl_rad).tolist(),
            "condition_number": self.condition_number,
            "parameters": self.parameters,
            "candidates": self.candidates,
            "box": asdict(self.box),
        }


def identification_jacobian(
    model: RobotModel, Q_rad: np.ndarray, p_f_smr_mm: np.ndarray | tuple[float, float, float]
) -> np.ndarray:
    """d p_b / d x for every pose: (N, 3, 9 + 10n), base at identity (mm per mm / per rad / per
    µrad·N⁻¹·m⁻¹ of compliance / per rad of angle harmonic), in the identification's layout.

    Base and SMR columns are analytic; joint parameters by central differences of fk_batch.
    A base transform in front only rotates every 3-row block, which leaves the singular values
    unchanged, so the identity base loses nothing for conditioning.
    """
    s = np.asarray(p_f_smr_mm, dtype=float).reshape(3)
    H = fk_batch(model, Q_rad)
    p = H[:, :3, :3] @ s + H[:, :3, 3]
    N, n = len(p), model.n_joints
    J = np.zeros((N, 3, 9 + 10 * n))
    J[:, :, 0:3] = np.eye(3)
    for k in range(3):
        J[:, :, 3 + k] = np.cross(np.eye(3)[k], p)
    J[:, :, 6:9] = H[:, :3, :3]
    for i in range(n):
        for k, field in enumerate(_JOINT_FIELDS):
            cols = []
            for sign in (1.0, -1.0):
                values = np.array(getattr(model, field), dtype=float)
                values[i] += sign * _FD_STEP
                Hd = fk_batch(model.replace(**{field: values}), Q_rad)
                cols.append(Hd[:, :3, :3] @ s + Hd[:, :3, 3])
            J[:, :, 9 + 5 * i + k] = (cols[0] - cols[1]) / (2 * _FD_STEP)
        cols = []
        for sign in (1.0, -1.0):
            c = np.array(model.compliance_rad_per_nm, dtype=float)
            c[i] += sign * 1e-6 * _FD_STEP  # _FD_STEP µrad per N·m
            Hd = fk_batch(model.replace(compliance_rad_per_nm=c), Q_rad)
            cols.append(Hd[:, :3, :3] @ s + Hd[:, :3, 3])
        J[:, :, 9 + 5 * n + i] = (cols[0] - cols[1]) / (2 * _FD_STEP)
        for k in range(4):
            cols = []
            for sign in (1.0, -1.0):
                h = np.array(model.harmonics_rad, dtype=float)
                h[i, k] += sign * _FD_STEP
                Hd = fk_batch(model.replace(harmonics_rad=h), Q_rad)
                cols.append(Hd[:, :3, :3] @ s + Hd[:, :3, 3])
            J[:, :, 9 + 6 * n + 4 * i + k] = (cols[0] - cols[1]) / (2 * _FD_STEP)
    return J


def condition_number(J: np.ndarray) -> float:
    """σ_max/σ_min of J (rows × parameters, or (N, 3, p)) with unit-norm columns."""
    A = J.reshape(-1, J.shape[-1])
    norms = np.linalg.norm(A, axis=0)
    A = A / np.where(norms > 0, norms, 1.0)
    sv = np.linalg.svd(A, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")


def candidate_poses(
    model: RobotModel,
    box: WorkspaceBox,
    count: int,
    rng: np.random.Generator,
    around_q_rad: np.ndarray | None = None,
    spread_rad: float = np.radians(30.0),
) -> np.ndarray:
    """Up to `count` random model joint vectors (rad) whose nominal flange lies in the box.

    With `around_q_rad` (K×n model joints, e.g. the measuring postures) each candidate is one of
    them moved by up to ±`spread_rad` per joint: a local campaign, whose identified model fits
    best where the robot measures (unmodelled effects such as gravity compliance vary less there).
    """
    margin = np.radians(box.joint_margin_deg)
    lo = np.maximum(model.q_min_rad + margin, -np.pi)
    hi = np.minimum(model.q_max_rad - margin, np.pi)
    if np.any(lo >= hi):
        raise CalibrationError("workspace box: joint margin leaves no range for some joint")
    centres = None
    if around_q_rad is not None:
        centres = np.asarray(around_q_rad, dtype=float).reshape(-1, model.n_joints)
        if len(centres) == 0 or not np.all(np.isfinite(centres)):
            raise CalibrationError("campaign: around_q_rad must hold finite joint vectors")
    kept: list[np.ndarray] = []
    for _ in range(50):
        if centres is None:
            Q = rng.uniform(lo, hi, (4 * count, model.n_joints))
        else:
            pick = centres[rng.integers(0, len(centres), 4 * count)]
            Q = pick + rng.uniform(-spread_rad, spread_rad, pick.shape)
            below = np.any(model.q_min_rad + margin > Q, axis=1)
            above = np.any(model.q_max_rad - margin < Q, axis=1)
            Q = Q[~below & ~above]
        if model.n_joints >= 5:
            Q = Q[np.abs(Q[:, 4]) >= np.radians(box.min_wrist_bend_deg)]
        t = fk_batch(model, Q)[:, :3, 3]
        inside = np.ones(len(Q), bool)
        for axis, (a, b) in enumerate((box.x_mm, box.y_mm, box.z_mm)):
            inside &= (t[:, axis] >= a) & (t[:, axis] <= b)
        kept.extend(Q[inside])
        if len(kept) >= count:
            break
    return np.array(kept[:count]).reshape(-1, model.n_joints)


def plan_campaign(
    model: RobotModel,
    n_poses: int,
    smr_guess_mm: np.ndarray | tuple[float, float, float],
    box: WorkspaceBox | None = None,
    candidates: int = 1500,
    seed: int = 0,
    max_condition: float = 1e4,
    around_q_rad: np.ndarray | None = None,
    spread_rad: float = np.radians(30.0),
) -> PoseCampaign:
    """N poses chosen D-optimally among random candidates in the box (see the module docstring).

    `smr_guess_mm` is the SMR's rough position on the flange (the holder drawing);
    `around_q_rad` / `spread_rad` make it a local campaign (see `candidate_poses`). Raises
    CalibrationError when N poses cannot give 3N ≥ parameters equations, when the box holds too
    few candidates, or when the best choice is still worse conditioned than `max_condition`.
    """
    box = box or WorkspaceBox()
    from station.kinematics import select_parameters  # scipy.optimize: on first use

    free, _ = select_parameters(model)
    need = int(np.ceil(len(free) / 3)) + 1
    if n_poses < need:
        raise CalibrationError(
            f"campaign: {n_poses} poses for {len(free)} identifiable parameters; needs at least "
            f"{need} (and several times more for a robust fit)"
        )
    rng = np.random.default_rng(seed)
    pool = candidate_poses(model, box, candidates, rng, around_q_rad, spread_rad)
    if len(pool) < n_poses:
        raise CalibrationError(
            f"campaign: only {len(pool)} candidate poses put the flange in the box {box}; "
            f"needs {n_poses}: widen the box"
        )
    J = identification_jacobian(model, pool, smr_guess_mm)[:, :, free]
    scale = np.sqrt(np.mean(J**2, axis=(0, 1)))
    Js = J / np.where(scale > 0, scale, 1.0)
    A = 1e-6 * len(pool) * np.eye(len(free))
    chosen: list[int] = []
    available = np.ones(len(pool), bool)
    for _ in range(n_poses):
        Ainv = np.linalg.inv(A)
        M = np.eye(3) + Js @ Ainv @ np.swapaxes(Js, 1, 2)
        gain = np.linalg.slogdet(M)[1]
        gain[~available] = -np.inf
        best = int(np.argmax(gain))
        chosen.append(best)
        available[best] = False
        A = A + Js[best].T @ Js[best]
    Q = pool[chosen]
    cond = condition_number(J[chosen])
    if cond > max_condition:
        raise CalibrationError(
            f"campaign: the best {n_poses} poses give a condition number {cond:.3g} > "
            f"{max_condition:g}: more poses or a larger box"
        )
    return PoseCampaign(
        q_rad=Q,
        q_ctrl_rad=model.joints_to_controller(Q),
        condition_number=cond,
        parameters=len(free),
        candidates=len(pool),
        box=box,
    )
