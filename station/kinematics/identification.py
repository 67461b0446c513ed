"""Kinematic identification from tracker measurements of an SMR on the flange (paper method 2c).

Measurement model, pose j with model joint angles q_j (rad) and tracker point p_t,j (mm):

    p_t,j = H_t_b · H_b_f(q_j; DH + Δ) · p_f_smr,
    H_t_b = H_0 · T(t_x, t_y, t_z) · Rx(r_x) · Ry(r_y) · Rz(r_z)

Estimated: per joint Δtheta_offset, Δd, Δa, Δalpha (and Δbeta instead of Δd for a link whose two
joint axes are parallel, Hayati's parameterisation: standard DH's d and common normal jump under a
small misalignment of parallel axes), the tracker←base transform (6) and the SMR offset on the
flange (3). H_0 comes from a rigid registration of the nominal prediction. For the joints the
model marks `identify_compliance`, also the joint's gravity compliance c_i (µrad per N·m): the
chain is evaluated at q_i + c_i · τ_i(q) with τ from the model's nominal mass model on the
corrected chain (`station.kinematics.dh.gravity_torques_nm`), exactly as the identified model's
FK evaluates it, so the identified model bends as the robot does. For the joints the model
marks `identify_harmonics`, also the four angle harmonics of the joint (c1, s1, c2, s2: the
link angle is q_i + c1 cos q_i + s1 sin q_i + c2 cos 2q_i + s2 sin 2q_i, the gravity deflection
taken there): their Jacobian columns are the joint angle's times cos q_i, sin q_i, cos 2q_i,
sin 2q_i, a model class the station may choose per joint (all 24 structurally identifiable on
a 6R arm with the SMR off the flange axis).

Redundant parameters (exact, structural) are found from the column-normalised identification
Jacobian at the nominal model over a fixed set of generic poses: parameters are taken in a
priority order (base, SMR, then joints base to flange) and one is kept only if it raises the rank.
For a 6R arm measured by position only this fixes theta_1 (≡ base r_z), d_1 (≡ base t_z) and all
of link 6 (≡ SMR offset), and d of each Hayati link; 27 parameters remain (29 with the UP50N's
two compliances). Whether the *data* excite the remaining ones is checked on the data's own
Jacobian (condition number limit), then `scipy.optimize.least_squares` (Levenberg-Marquardt,
analytic Jacobian) solves for them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, overload

import numpy as np
from scipy.optimize import least_squares

from station.geometry import GeometryError, register_points
from station.kinematics.dh import check_joint_batch, fk_batch, gravity_torques_nm
from station.kinematics.errors import InsufficientDataError, UnidentifiableError
from station.kinematics.robot_model import RobotModel

# Angle between consecutive joint axes below which a link uses Hayati's parameterisation.
PARALLEL_AXES_DEG = 5.0
# Relative singular value below which a parameter is structurally redundant.
STRUCTURAL_RANK_TOL = 1e-8
# Generic poses and SMR offset for the structural analysis (data independent).
_STRUCTURAL_POSES = 40
_STRUCTURAL_SMR_MM = np.array([61.0, -47.0, 83.0])

_BASE = ("tx_mm", "ty_mm", "tz_mm", "rx_deg", "ry_deg", "rz_deg")
_SMR = ("x_mm", "y_mm", "z_mm")
_JOINT = ("theta_offset_deg", "d_mm", "a_mm", "alpha_deg", "beta_deg")
# Per joint parameter: (factor kind, local axis 0/1/2 = x/y/z); order as applied in the link.
_JOINT_FACTORS = (("rot", 2), ("trans", 2), ("trans", 0), ("rot", 0), ("rot", 1))
_BASE_FACTORS = (("trans", 0), ("trans", 1), ("trans", 2), ("rot", 0), ("rot", 1), ("rot", 2))
# Per joint angle harmonic (c1, s1, c2, s2 of RobotModel.harmonics_rad): its basis function.
_HARMONICS = ("harmonic_cos1_deg", "harmonic_sin1_deg", "harmonic_cos2_deg", "harmonic_sin2_deg")


def _harmonic_basis(Q: np.ndarray) -> np.ndarray:
    """cos q, sin q, cos 2q, sin 2q per pose and joint: (N, n, 4)."""
    return np.stack([np.cos(Q), np.sin(Q), np.cos(2 * Q), np.sin(2 * Q)], axis=-1)


@dataclass(frozen=True)
class _Layout:
    """Names and kinds of the full parameter vector: base (6), SMR (3), 5 per joint, one
    compliance per joint (µrad per N·m), then 4 angle harmonics per joint (rad)."""

    names: tuple[str, ...]
    is_angle: np.ndarray

    @classmethod
    def of(cls, model: RobotModel) -> _Layout:
        names = [f"base.{b}" for b in _BASE] + [f"smr.{s}" for s in _SMR]
        names += [f"{j}.{p}" for j in model.joint_names for p in _JOINT]
        names += [f"{j}.compliance_urad_per_nm" for j in model.joint_names]
        names += [f"{j}.{h}" for j in model.joint_names for h in _HARMONICS]
        return cls(tuple(names), np.array([n.endswith("_deg") for n in names]))

    @staticmethod
    def joint_index(i: int, k: int) -> int:
        return 9 + 5 * i + k

    @staticmethod
    def compliance_index(n_joints: int, i: int) -> int:
        return 9 + 5 * n_joints + i

    @staticmethod
    def harmonic_index(n_joints: int, i: int, k: int) -> int:
        return 9 + 6 * n_joints + 4 * i + k


def _dh_deltas(model: RobotModel, x: np.ndarray) -> np.ndarray:
    """The per-joint DH corrections of x, (n, 5)."""
    return x[9 : 9 + 5 * model.n_joints].reshape(-1, 5)


def _compliance(model: RobotModel, x: np.ndarray) -> np.ndarray:
    """Joint compliances (rad per N·m) of the model corrected by x."""
    n = model.n_joints
    return model.compliance_rad_per_nm + 1e-6 * x[9 + 5 * n : 9 + 6 * n]


def _harmonics(model: RobotModel, x: np.ndarray) -> np.ndarray:
    """Joint-angle harmonic amplitudes (n, 4; rad) of the model corrected by x."""
    n = model.n_joints
    return model.harmonics_rad + x[9 + 6 * n : 9 + 10 * n].reshape(n, 4)


def _dh_vector(model: RobotModel) -> np.ndarray:
    """Nominal values of the per-joint parameters in layout order (n, 5): rad / mm."""
    return np.column_stack(
        [model.theta_offset_rad, model.d_mm, model.a_mm, model.alpha_rad, model.beta_rad]
    )


@overload
def _chain(
    model: RobotModel, H_0: np.ndarray, x: np.ndarray, Q: np.ndarray, with_jacobian: Literal[True]
) -> tuple[np.ndarray, np.ndarray]: ...
@overload
def _chain(
    model: RobotModel, H_0: np.ndarray, x: np.ndarray, Q: np.ndarray, with_jacobian: Literal[False]
) -> tuple[np.ndarray, None]: ...
def _chain(
    model: RobotModel, H_0: np.ndarray, x: np.ndarray, Q: np.ndarray, with_jacobian: bool
) -> tuple[np.ndarray, np.ndarray | None]:
    """Predicted tracker points (N, 3) and optionally d p / d x (N, 3, len(x)).

    x is the full parameter vector: base corrections, SMR offset (mm, in the flange), DH deltas.
    Every parameter enters as one elementary rotation or translation about/along a local axis,
    so its derivative is axis × (p − o) or axis in tracker coordinates.
    """
    N = len(Q)
    R = np.broadcast_to(H_0[:3, :3], (N, 3, 3)).copy()
    o = np.broadcast_to(H_0[:3, 3], (N, 3)).copy()
    axes: list[tuple[int, str, np.ndarray, np.ndarray]] = []

    def apply(kind: str, axis: int, value: np.ndarray | float, index: int) -> None:
        nonlocal o
        if with_jacobian:
            axes.append((index, kind, R[:, :, axis].copy(), o.copy()))
        if kind == "trans":
            o = o + np.asarray(value)[..., None] * R[:, :, axis]
        else:
            _rotate_about_local(R, axis, np.asarray(value)[..., None])

    for k, (kind, axis) in enumerate(_BASE_FACTORS):
        apply(kind, axis, x[k], k)
    dh = _dh_vector(model) + _dh_deltas(model, x)
    # the joints with their angle harmonics, then the gravity torques (N·m) of the nominal mass
    # model on the corrected rigid chain there: what the identified model's FK will use (the
    # torques' change with x is left out of the Jacobian)
    basis = _harmonic_basis(Q)
    Qh = Q + np.einsum("nik,ik->ni", basis, _harmonics(model, x))
    tau = gravity_torques_nm(_apply_deltas(model, x, model.description, harmonics=False), Qh)
    q = Qh + _compliance(model, x) * tau
    for i in range(model.n_joints):
        for k, (kind, axis) in enumerate(_JOINT_FACTORS):
            value = dh[i, k] + q[:, i] if k == 0 else dh[i, k]
            apply(kind, axis, value, _Layout.joint_index(i, k))
    s_f = x[6:9]
    p = o + R @ s_f
    if not with_jacobian:
        return p, None
    J = np.zeros((N, 3, len(x)))
    J[:, :, 6:9] = R
    for index, kind, a, origin in axes:
        J[:, :, index] = a if kind == "trans" else np.cross(a, p - origin)
    for i in range(model.n_joints):  # d p / d c_i = d p / d q_i · τ_i (µrad per N·m)
        J[:, :, _Layout.compliance_index(model.n_joints, i)] = (
            J[:, :, _Layout.joint_index(i, 0)] * 1e-6 * tau[:, i, None]
        )
        for k in range(4):  # d p / d h_ik = d p / d q_i · basis_k(q_i)
            J[:, :, _Layout.harmonic_index(model.n_joints, i, k)] = (
                J[:, :, _Layout.joint_index(i, 0)] * basis[:, i, k, None]
            )
    return p, J


def _rotate_about_local(R: np.ndarray, axis: int, angle: np.ndarray) -> None:
    """R ← R · Rot(local axis, angle) in place, R (N, 3, 3), angle scalar or (N, 1)."""
    c, s = np.cos(angle), np.sin(angle)
    u, v = {0: (1, 2), 1: (2, 0), 2: (0, 1)}[axis]  # right-handed pair around `axis`
    cu = R[:, :, u].copy()
    R[:, :, u] = c * cu + s * R[:, :, v]
    R[:, :, v] = c * R[:, :, v] - s * cu


def _parallel_links(model: RobotModel) -> list[int]:
    """Links i (0-based, not the last) whose joint axes z_{i-1} and z_i are nearly parallel."""
    cos_angle = np.abs(np.cos(model.alpha_rad) * np.cos(model.beta_rad))
    limit = np.cos(np.radians(PARALLEL_AXES_DEG))
    return [i for i in range(model.n_joints - 1) if cos_angle[i] > limit]


def _generic_poses(model: RobotModel, n: int) -> np.ndarray:
    rng = np.random.default_rng(20260101)
    lo = np.maximum(model.q_min_rad, -np.pi)
    hi = np.minimum(model.q_max_rad, np.pi)
    return rng.uniform(lo, hi, (n, model.n_joints))


def _normalised(J: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(J, axis=0)
    return J / np.where(norms > 0, norms, 1.0)


@dataclass(frozen=True)
class FixedParameter:
    """A parameter held at its nominal value, and why."""

    name: str
    reason: str


def select_parameters(model: RobotModel) -> tuple[list[int], list[FixedParameter]]:
    """Indices (full layout) of the identifiable parameters, and the fixed ones with reasons."""
    layout = _Layout.of(model)
    hayati = _parallel_links(model)
    fixed: list[FixedParameter] = []
    candidates: list[int] = list(range(9))
    for i in range(model.n_joints):
        for k in range(5):
            idx = _Layout.joint_index(i, k)
            name = layout.names[idx]
            if k == 1 and i in hayati:
                nxt = model.joint_names[i + 1]
                fixed.append(
                    FixedParameter(
                        name,
                        f"Hayati link: axes of {model.joint_names[i]} and {nxt} are parallel, "
                        f"the offset along them is carried by the next link's d",
                    )
                )
            elif k == 4 and i not in hayati:
                fixed.append(FixedParameter(name, "standard DH link: no rotation about y"))
            else:
                candidates.append(idx)
    for i in range(model.n_joints):
        idx = _Layout.compliance_index(model.n_joints, i)
        if model.identify_compliance[i]:
            candidates.append(idx)
        else:
            held = 1e6 * model.compliance_rad_per_nm[i]
            reason = "identify_compliance is off for this joint"
            fixed.append(FixedParameter(layout.names[idx], f"{reason} (held at {held:g})"))
    for i in range(model.n_joints):
        for k in range(4):
            idx = _Layout.harmonic_index(model.n_joints, i, k)
            if model.identify_harmonics[i]:
                candidates.append(idx)
            else:
                held = np.degrees(model.harmonics_rad[i, k])
                reason = "identify_harmonics is off for this joint"
                fixed.append(FixedParameter(layout.names[idx], f"{reason} (held at {held:g}°)"))
    x = np.zeros(len(layout.names))
    x[6:9] = _STRUCTURAL_SMR_MM
    _, J = _chain(model, np.eye(4), x, _generic_poses(model, _STRUCTURAL_POSES), True)
    J = _normalised(J.reshape(-1, len(x)))
    kept: list[int] = []
    for idx in candidates:
        trial = J[:, [*kept, idx]]
        sv = np.linalg.svd(trial, compute_uv=False)
        if sv[-1] > STRUCTURAL_RANK_TOL * sv[0]:
            kept.append(idx)
            continue
        coef = np.linalg.lstsq(J[:, kept], J[:, idx], rcond=None)[0]
        partners = [layout.names[kept[j]] for j in np.flatnonzero(np.abs(coef) > 1e-6)]
        fixed.append(
            FixedParameter(layout.names[idx], "redundant with " + ", ".join(partners or ["-"]))
        )
    return kept, fixed


@dataclass(frozen=True)
class ParameterEstimate:
    """One estimated parameter in report units (mm or deg), with its 1σ standard deviation.

    `start` is the nominal value for DH parameters, 0 for the base corrections (relative to the
    registration H_0) and the linear start estimate for the SMR offset.
    """

    name: str
    start: float
    identified: float
    std: float

    @property
    def delta(self) -> float:
        return self.identified - self.start


@dataclass(frozen=True)
class IdentificationReport:
    """Figures of one identification (mm, deg). RMS and max are over per-pose 3D distances.

    `condition_number` is σ_max/σ_min of the identification Jacobian with unit-norm columns at
    the solution. `nominal_*` are the same figures for the nominal model with only base and
    SMR offset fitted to the same poses: what compensation gains.
    """

    robot: str
    n_poses: int
    n_holdout: int
    estimated: list[ParameterEstimate]
    fixed: list[FixedParameter]
    hayati_links: list[str]
    condition_number: float
    residual_rms_mm: float
    residual_max_mm: float
    nominal_residual_rms_mm: float
    holdout_rms_mm: float | None
    holdout_max_mm: float | None
    nominal_holdout_rms_mm: float | None
    nominal_holdout_max_mm: float | None
    evaluations: int
    H_t_b: np.ndarray = field(repr=False)
    p_f_smr_mm: np.ndarray = field(repr=False)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "robot": self.robot,
            "n_poses": self.n_poses,
            "n_holdout": self.n_holdout,
            "parameters_estimated": [
                {
                    "name": p.name,
                    "start": p.start,
                    "identified": p.identified,
                    "delta": p.delta,
                    "std": p.std,
                }
                for p in self.estimated
            ],
            "parameters_fixed": [{"name": p.name, "reason": p.reason} for p in self.fixed],
            "hayati_links": self.hayati_links,
            "condition_number": self.condition_number,
            "residual_rms_mm": self.residual_rms_mm,
            "residual_max_mm": self.residual_max_mm,
            "nominal_residual_rms_mm": self.nominal_residual_rms_mm,
            "holdout_rms_mm": self.holdout_rms_mm,
            "holdout_max_mm": self.holdout_max_mm,
            "nominal_holdout_rms_mm": self.nominal_holdout_rms_mm,
            "nominal_holdout_max_mm": self.nominal_holdout_max_mm,
            "evaluations": self.evaluations,
            "H_t_b": self.H_t_b.tolist(),
            "p_f_smr_mm": self.p_f_smr_mm.tolist(),
        }


@dataclass(frozen=True)
class IdentificationResult:
    """The identified model (a RobotModel like any other), base, SMR offset and the report.

    `covariance` is that of the estimated parameters `parameters` (layout names; internal units:
    rad, mm, µrad per N·m), (JᵀJ)⁻¹ scaled by the residual's σ̂² = Σr² / (3N − p);
    `sigma_fit_mm` that σ̂ (per coordinate). See `point_jacobian`.
    """

    model: RobotModel
    H_t_b: np.ndarray
    p_f_smr_mm: np.ndarray
    report: IdentificationReport
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)
    parameters: tuple[str, ...] = ()
    sigma_fit_mm: float = 0.0


def predict_smr_points(
    model: RobotModel, H_t_b: np.ndarray, p_f_smr_mm: np.ndarray, Q_rad: np.ndarray
) -> np.ndarray:
    """Tracker coordinates (N, 3, mm) of an SMR at p_f_smr_mm on the flange, joints Q (N×n)."""
    H = np.asarray(H_t_b, dtype=float) @ fk_batch(model, Q_rad)
    return H[:, :3, :3] @ np.asarray(p_f_smr_mm, dtype=float) + H[:, :3, 3]


def _check_data(
    model: RobotModel, Q: np.ndarray, P: np.ndarray, what: str
) -> tuple[np.ndarray, np.ndarray]:
    try:
        Q = check_joint_batch(model, Q)
    except ValueError as exc:
        raise InsufficientDataError(f"{what} joints: {exc}") from None
    P = np.asarray(P, dtype=float)
    if P.shape != (len(Q), 3) or not np.all(np.isfinite(P)):
        raise InsufficientDataError(
            f"{what} tracker points: expected {len(Q)}×3 finite values, got shape {P.shape}"
        )
    return Q, P


def _initial_base(
    model: RobotModel, Q: np.ndarray, P_t: np.ndarray, s_guess: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """H_t_b and SMR offset from the nominal model: registration alternated with a linear solve."""
    H_b_f = fk_batch(model, Q)
    s = s_guess.copy()
    for _ in range(4):
        P_b = H_b_f[:, :3, :3] @ s + H_b_f[:, :3, 3]
        try:
            H_t_b = register_points(P_b, P_t).H_a_b
        except GeometryError as exc:
            raise InsufficientDataError(f"tracker points cannot fix the base: {exc}") from None
        A = (H_t_b[:3, :3] @ H_b_f[:, :3, :3]).reshape(-1, 3)
        rhs = (P_t - H_b_f[:, :3, 3] @ H_t_b[:3, :3].T - H_t_b[:3, 3]).reshape(-1)
        s = np.linalg.lstsq(A, rhs, rcond=None)[0]
    return H_t_b, s


def _solve(
    model: RobotModel,
    H_0: np.ndarray,
    x0: np.ndarray,
    free: list[int],
    Q: np.ndarray,
    P_t: np.ndarray,
) -> tuple[np.ndarray, Any]:
    def full(z: np.ndarray) -> np.ndarray:
        x = x0.copy()
        x[free] = z
        return x

    def fun(z: np.ndarray) -> np.ndarray:
        return (_chain(model, H_0, full(z), Q, False)[0] - P_t).reshape(-1)

    def jac(z: np.ndarray) -> np.ndarray:
        J = _chain(model, H_0, full(z), Q, True)[1]
        return J.reshape(-1, len(x0))[:, free]

    sol = least_squares(
        fun, x0[free], jac=jac, method="lm", x_scale="jac", xtol=1e-14, ftol=1e-14, gtol=1e-14
    )
    return full(sol.x), sol


def _base_transform(H_0: np.ndarray, x: np.ndarray) -> np.ndarray:
    """H_t_b = H_0 · T(t) · Rx · Ry · Rz from the six base corrections x[:6]."""
    H = H_0.copy()
    for k, (kind, axis) in enumerate(_BASE_FACTORS):
        if kind == "trans":
            H[:3, 3] += x[k] * H[:3, axis]
        else:
            R = H[None, :3, :3].copy()
            _rotate_about_local(R, axis, np.array(x[k]))
            H[:3, :3] = R[0]
    return H


def _distances(
    model: RobotModel, H_0: np.ndarray, x: np.ndarray, Q: np.ndarray, P: np.ndarray
) -> tuple[float, float]:
    d = np.linalg.norm(_chain(model, H_0, x, Q, False)[0] - P, axis=1)
    return float(np.sqrt(np.mean(d**2))), float(d.max())


def _apply_deltas(
    model: RobotModel, x: np.ndarray, description: str, harmonics: bool = True
) -> RobotModel:
    """The model corrected by x; `harmonics` False: without any angle harmonics (the rigid
    chain the gravity torques are taken on, at joints that already carry them)."""
    dh = _dh_vector(model) + _dh_deltas(model, x)
    return model.replace(
        theta_offset_rad=dh[:, 0],
        d_mm=dh[:, 1],
        a_mm=dh[:, 2],
        alpha_rad=dh[:, 3],
        beta_rad=dh[:, 4],
        compliance_rad_per_nm=_compliance(model, x),
        harmonics_rad=_harmonics(model, x) if harmonics else np.zeros((model.n_joints, 4)),
        description=description,
    )


def identify(
    model: RobotModel,
    Q_rad: np.ndarray,
    P_t_mm: np.ndarray,
    *,
    smr_guess_mm: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0),
    holdout_Q_rad: np.ndarray | None = None,
    holdout_P_t_mm: np.ndarray | None = None,
    max_condition: float = 1e6,
) -> IdentificationResult:
    """Identify DH errors, H_t_b and the SMR offset from N poses (model joints in rad, mm).

    `smr_guess_mm` is a rough SMR position on the flange (refined linearly before the fit).
    Holdout poses, when given, are only evaluated. Raises InsufficientDataError (too few poses,
    bad arrays) or UnidentifiableError (condition number above `max_condition`).
    """
    Q, P_t = _check_data(model, Q_rad, P_t_mm, "measurement")
    holdout = None
    if holdout_Q_rad is not None or holdout_P_t_mm is not None:
        if holdout_Q_rad is None or holdout_P_t_mm is None:
            raise InsufficientDataError("holdout: give both joints and tracker points, or neither")
        holdout = _check_data(model, holdout_Q_rad, holdout_P_t_mm, "holdout")
    layout = _Layout.of(model)
    free, fixed = select_parameters(model)
    need = int(np.ceil(len(free) / 3))
    if len(Q) < need:
        raise InsufficientDataError(
            f"{len(Q)} poses give {3 * len(Q)} equations for {len(free)} identifiable "
            f"parameters: need at least {need} poses (and many more for a useful fit)"
        )
    H_0, s0 = _initial_base(model, Q, P_t, np.asarray(smr_guess_mm, dtype=float).reshape(3))
    x0 = np.zeros(len(layout.names))
    x0[6:9] = s0

    _, J0 = _chain(model, H_0, x0, Q, True)
    Jn = _normalised(J0.reshape(-1, len(x0))[:, free])
    _, sv, Vt = np.linalg.svd(Jn, full_matrices=False)
    if sv[-1] * max_condition < sv[0]:
        weak = np.argsort(-np.abs(Vt[-1]))[:3]
        names = ", ".join(layout.names[free[j]] for j in weak)
        raise UnidentifiableError(
            f"the {len(Q)} poses do not excite every parameter: condition number "
            f"{sv[0] / max(sv[-1], 1e-300):.3g} > {max_condition:.3g}; weakest combination "
            f"involves {names} (vary the joints more)"
        )

    x, sol = _solve(model, H_0, x0, free, Q, P_t)
    x_nom, _ = _solve(model, H_0, x0, list(range(9)), Q, P_t)

    J = sol.jac
    sv = np.linalg.svd(_normalised(J), compute_uv=False)
    dof = max(3 * len(Q) - len(free), 1)
    sigma2 = float(np.sum(sol.fun**2)) / dof
    cov = np.linalg.pinv(J.T @ J) * sigma2
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))

    H_t_b = _base_transform(H_0, x)
    offset = np.zeros(len(x0))
    n5, n6 = 9 + 5 * model.n_joints, 9 + 6 * model.n_joints
    offset[9:n5] = _dh_vector(model).reshape(-1)
    offset[n5:n6] = 1e6 * model.compliance_rad_per_nm
    offset[n6:] = model.harmonics_rad.reshape(-1)
    start, value = x0 + offset, x + offset
    estimated = []
    for j, idx in enumerate(free):
        unit = np.degrees if layout.is_angle[idx] else float
        estimated.append(
            ParameterEstimate(
                layout.names[idx],
                float(unit(start[idx])),
                float(unit(value[idx])),
                float(unit(std[j])),
            )
        )

    rms, mx = _distances(model, H_0, x, Q, P_t)
    nom_rms, _ = _distances(model, H_0, x_nom, Q, P_t)
    h: tuple[float | None, ...] = (None, None, None, None)
    if holdout is not None:
        Qh, Ph = holdout
        h = (*_distances(model, H_0, x, Qh, Ph), *_distances(model, H_0, x_nom, Qh, Ph))

    identified = _apply_deltas(
        model,
        x,
        f"{model.name} identified from {len(Q)} tracker poses "
        f"(residual RMS {rms:.4f} mm); base and SMR offset in the identification report",
    )
    report = IdentificationReport(
        robot=model.name,
        n_poses=len(Q),
        n_holdout=0 if holdout is None else len(holdout[0]),
        estimated=estimated,
        fixed=fixed,
        hayati_links=[model.joint_names[i] for i in _parallel_links(model)],
        condition_number=float(sv[0] / sv[-1]),
        residual_rms_mm=rms,
        residual_max_mm=mx,
        nominal_residual_rms_mm=nom_rms,
        holdout_rms_mm=h[0],
        holdout_max_mm=h[1],
        nominal_holdout_rms_mm=h[2],
        nominal_holdout_max_mm=h[3],
        evaluations=int(sol.nfev),
        H_t_b=H_t_b,
        p_f_smr_mm=x[6:9].copy(),
    )
    return IdentificationResult(
        identified,
        H_t_b,
        x[6:9].copy(),
        report,
        cov,
        tuple(layout.names[i] for i in free),
        float(np.sqrt(sigma2)),
    )


def point_jacobian(
    model: RobotModel,
    H_0: np.ndarray,
    Q_rad: np.ndarray,
    p_f_mm: np.ndarray,
    names: tuple[str, ...],
) -> np.ndarray:
    """d p / d x (N, 3, len(names)) of the point p_f_mm on the flange, p = H_0 · FK(q) · p_f,
    for the named identification parameters at `model` (deltas about it; the base ones right
    perturbations of H_0); frame of H_0's parent, mm per internal unit."""
    layout = _Layout.of(model)
    index = {n: i for i, n in enumerate(layout.names)}
    unknown = [n for n in names if n not in index]
    if unknown:
        raise ValueError(f"parameters: {unknown} are not parameters of {model.name}")
    x = np.zeros(len(layout.names))
    x[6:9] = np.asarray(p_f_mm, dtype=float)
    Q = check_joint_batch(model, Q_rad)
    J = _chain(model, np.asarray(H_0, dtype=float), x, Q, True)[1]
    return J[:, :, [index[n] for n in names]]
