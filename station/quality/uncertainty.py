"""Measurement uncertainty by Monte Carlo (JCGM 101:2008, GUM supplement 1), pure machinery.

A model maps draws of the inputs to the output: `model(draws) -> y`, where `draws[name]` holds M
draws of input `name` (shape (M,) or (M, k)) and y has shape (M,) (one feature value, mm). The
inputs are distributions (`Gaussian`, `MultivariateGaussian` for a covariance such as a
calibration's, `Uniform`): sensor noise, sensor-calibration covariance, robot repeatability,
tracker/arm uncertainty, whatever the chain has.

U95 is the half-width of the shortest 95 % coverage interval (S1 §7.7). The number of trials is
adaptive (S1 §7.9): batches of M = max(⌈100/(1 − p)⌉, 10⁴) trials until twice the standard
deviation of the batch means of y, u(y) and both interval ends is within the numerical tolerance
δ of u(y) at `ndig` significant digits (S1 §7.9.2). `coverage(errors, U)` is the validation
helper: the fraction of actual errors inside ±U. `point_in_w` is a building block for chain
models: a point measured in S mapped into W through draws of the sensor pose.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np


class UncertaintyError(ValueError):
    """Bad inputs or a model that does not give one finite value per trial."""


@dataclass(frozen=True)
class Gaussian:
    mean: float
    sigma: float

    def draw(self, rng: np.random.Generator, m: int) -> np.ndarray:
        return rng.normal(self.mean, self.sigma, m)


@dataclass(frozen=True)
class MultivariateGaussian:
    mean: Sequence[float] | np.ndarray
    cov: Sequence[Sequence[float]] | np.ndarray

    def draw(self, rng: np.random.Generator, m: int) -> np.ndarray:
        return self.from_standard(rng.standard_normal((m, len(self.mean))))

    def from_standard(self, z: np.ndarray) -> np.ndarray:
        """Draws from standard-normal draws z (M, k): mean + A z with A Aᵀ = cov."""
        mean, cov = np.asarray(self.mean, float), np.asarray(self.cov, float)
        # eigh, not cholesky: a calibration covariance may be only positive semi-definite
        w, v = np.linalg.eigh(cov)
        if w.min() < -1e-12 * max(1.0, w.max()):
            raise UncertaintyError(f"cov: not positive semi-definite (eigenvalue {w.min():.3g})")
        a = v * np.sqrt(np.clip(w, 0.0, None))
        return mean + np.asarray(z, float) @ a.T


@dataclass(frozen=True)
class Uniform:
    low: float
    high: float

    def draw(self, rng: np.random.Generator, m: int) -> np.ndarray:
        return rng.uniform(self.low, self.high, m)


Distribution = Gaussian | MultivariateGaussian | Uniform
Model = Callable[[dict[str, np.ndarray]], np.ndarray]


@dataclass(frozen=True)
class McResult:
    """Output of the Monte Carlo: estimate y, standard uncertainty u, the shortest coverage
    interval [low, high] for probability p and `expanded` = its half-width (U95 for p 0.95),
    mm, over `trials` in `batches`."""

    y: float
    u: float
    low: float
    high: float
    expanded: float
    p: float
    trials: int
    batches: int
    converged: bool


def shortest_interval(y: np.ndarray, p: float = 0.95) -> tuple[float, float]:
    """The shortest interval holding a fraction p of the values y (S1 §7.7: q = pM rounded)."""
    s = np.sort(np.asarray(y, float))
    m = len(s)
    q = int(p * m + 0.5)
    if q >= m or q < 1:
        raise UncertaintyError(f"{m} values: too few for a {p:.0%} coverage interval")
    widths = s[q:] - s[: m - q]
    r = int(np.argmin(widths))
    return float(s[r]), float(s[r + q])


def _tolerance(u: float, ndig: int) -> float:
    """δ of S1 §7.9.2: u written as c·10^l with c of ndig digits; δ = 10^l / 2."""
    if u <= 0:
        return 0.0
    exponent = math.floor(math.log10(u)) - ndig + 1
    return 0.5 * 10.0**exponent


def propagate(
    model: Model,
    inputs: Mapping[str, Distribution],
    p: float = 0.95,
    ndig: int = 2,
    seed: int | None = 0,
    max_trials: int = 2_000_000,
) -> McResult:
    """Adaptive Monte Carlo (S1 §7.9) of `model` over `inputs`; stops at `max_trials` with
    `converged` False if the tolerance is not reached by then."""
    if not inputs:
        raise UncertaintyError("inputs: none given")
    if not 0 < p < 1:
        raise UncertaintyError(f"p: a coverage probability in (0, 1), got {p}")
    rng = np.random.default_rng(seed)
    batch = max(math.ceil(100 / (1 - p)), 10_000)
    ys: list[np.ndarray] = []
    stats: list[tuple[float, float, float, float]] = []
    while True:
        draws = {name: d.draw(rng, batch) for name, d in inputs.items()}
        y = np.asarray(model(draws), float)
        if y.shape != (batch,):
            raise UncertaintyError(f"model: expected {batch} values, got shape {y.shape}")
        if not np.all(np.isfinite(y)):
            raise UncertaintyError(f"model: {int(np.sum(~np.isfinite(y)))} values not finite")
        ys.append(y)
        lo, hi = shortest_interval(y, p)
        stats.append((float(y.mean()), float(y.std(ddof=1)), lo, hi))
        h = len(stats)
        if h < 2:
            continue
        all_y = np.concatenate(ys)
        delta = _tolerance(float(all_y.std(ddof=1)), ndig)
        spread = np.std(np.array(stats), axis=0, ddof=1) / math.sqrt(h)
        converged = bool(np.all(2 * spread <= delta))
        if converged or h * batch >= max_trials:
            lo, hi = shortest_interval(all_y, p)
            return McResult(
                float(all_y.mean()),
                float(all_y.std(ddof=1)),
                lo,
                hi,
                (hi - lo) / 2,
                p,
                h * batch,
                h,
                converged,
            )


def point_in_w(H_w_s: np.ndarray, p_s_mm: np.ndarray, xi_s: np.ndarray | None = None) -> np.ndarray:
    """Points p_w = H_w_s · Exp(ξ) · p_s for M draws (mm, W): `p_s_mm` (M, 3) or (3,) the point
    in S (with its noise), `xi_s` (M, 6) pose perturbations in S, right-multiplied: (rotation
    vector in rad, translation in mm), as a pose covariance in the sensor frame is expressed."""
    H = np.asarray(H_w_s, float)
    p = np.atleast_2d(np.asarray(p_s_mm, float))
    if H.shape != (4, 4) or p.shape[-1] != 3:
        raise UncertaintyError(f"H_w_s {H.shape} and p_s_mm {p.shape}: need 4×4 and (M, 3)")
    if xi_s is not None:
        xi = np.asarray(xi_s, float)
        if xi.ndim != 2 or xi.shape[1] != 6:
            raise UncertaintyError(f"xi_s: expected (M, 6) perturbations, got shape {xi.shape}")
        from scipy.spatial.transform import Rotation  # on first use: stationd starts without

        R = Rotation.from_rotvec(xi[:, :3]).as_matrix()
        p = np.einsum("mij,mj->mi", R, np.broadcast_to(p, (len(xi), 3))) + xi[:, 3:]
    return p @ H[:3, :3].T + H[:3, 3]


def coverage(errors: Sequence[float] | np.ndarray, U: Sequence[float] | np.ndarray) -> float:
    """Fraction of actual errors (measured − true) with |error| ≤ U (same shape, mm)."""
    e, u = np.asarray(errors, float), np.asarray(U, float)
    if e.shape != u.shape or e.size == 0:
        raise UncertaintyError(f"errors {e.shape} and U {u.shape}: need equal, non-empty shapes")
    if not (np.all(np.isfinite(e)) and np.all(np.isfinite(u))):
        raise UncertaintyError("errors and U must be finite numbers")
    return float(np.mean(np.abs(e) <= u))
