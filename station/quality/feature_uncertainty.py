"""Per-feature expanded uncertainty U95 through the measuring chain (GUM supplement 1).

The feature's error in W is the sum of independent zero-mean terms (mm, W):

- calibration: the active record's covariance carried to the feature point. Method 1: the
  posture's 6×6 pose covariance of H_w_s (`station.calibration.covariance`), Monte Carlo
  through `point_in_w` at the feature's point in S. Method 2c: the identification's
  parameter covariance through `point_jacobian` at the joints read, the hand-eye's and the
  fiducials' pose covariances, and the campaign's model-error σ (what the identified model
  leaves unexplained beyond the tracker's noise, per coordinate);
- robot repeatability (ISO 9283 RP from the robot model file, σ per axis = RP / 3.62 for an
  isotropic normal pose scatter, whose RP = l̄ + 3 s_l = (1.596 + 3 · 0.674) σ): method 1
  stores one sample of the pose at calibration and meets another at measurement, so 2σ²; for
  method 2c the joints read remove what the encoders see, and what they do not see is in the
  campaign's residual, hence in the model-error term (not added twice);
- sensor noise from the fits of that image: a hole's centre σ = rms √(2/N) in the sheet plane
  (circle fit of N edge points), the plane's rms / √n along the normal (n stripe points); a
  surface point's local plane rms / √N along the normal.

Terms a record or config does not give are left out and named in `lacks` (the sensor's own
calibration covariance, until sensor models carry one). The calibration and robot terms are
computed once per posture and calibration (`posture_cov`, cached); per feature only the
sensor term is added and U95 taken by Monte Carlo over `TRIALS` fixed standard-normal draws:
the 95 % quantile of |e| for holes (3D), the shortest 95 % interval's half-width of e · n for
surface points (along the normal; e · n is σ_n times a unit normal, so its interval is that of
the draws' first column scaled, computed once).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

import numpy as np

from station.calibration.method2 import Method2Calibration
from station.features import Feature
from station.geometry import invert, transform_points
from station.quality.uncertainty import MultivariateGaussian, point_in_w, shortest_interval

log = logging.getLogger(__name__)

TRIALS = 10_000
RP_PER_SIGMA = 1.596 + 3 * 0.674
SENSOR_CALIBRATION = "sensor_calibration"


def _sym(C: np.ndarray) -> np.ndarray:
    return np.asarray(0.5 * (C + C.T))


class ChainUncertainty:
    """U95 of one robot's features with one calibration record (method 1 or 2c)."""

    def __init__(
        self, robot: str, record: Mapping[str, Any], repeatability_mm: float | None, seed: int = 0
    ) -> None:
        self.robot = robot
        self.repeatability_mm = repeatability_mm
        self.method = str(record.get("method"))
        self.lacks: list[str] = [SENSOR_CALIBRATION]
        rng = np.random.default_rng(seed)
        self._z = rng.standard_normal((TRIALS, 3))
        self._xi_z = rng.standard_normal((TRIALS, 6))
        lo, hi = shortest_interval(self._z[:, 0])
        self._u95_standard = (hi - lo) / 2  # of the unit normal, from the same draws
        self._cache: dict[int, np.ndarray] = {}
        self._pose_cov: dict[str, np.ndarray] = {}
        self._cal: Method2Calibration | None = None
        self._H_w_t = None if record.get("H_w_t") is None else np.array(record["H_w_t"])
        rp_var = 0.0 if repeatability_mm is None else (repeatability_mm / RP_PER_SIGMA) ** 2
        if repeatability_mm is None:
            self.lacks.append("robot_repeatability")
        if self.method == "posture":
            block = (record.get("covariance") or {}).get("robots", {}).get(robot)
            if block is None:
                self.lacks.append("calibration")
            else:
                self._pose_cov = {p: np.array(m) for p, m in block["postures"].items()}
            self._robot_var = 2.0 * rp_var
        else:
            self._cal = Method2Calibration.from_dict(record["robots"][robot]["calibration"])
            # scipy.optimize comes with it (~0.3 s): here, once per calibration, not in a cycle
            import station.kinematics.identification  # noqa: F401

            modelled = self._cal.covariance is not None and self.method == "kinematic_compensated"
            if not modelled:
                self.lacks.append("calibration")
            # with a campaign's model-error term the repeatability is in it (module docstring)
            self._robot_var = 0.0 if modelled else rp_var

    def posture_cov(
        self, posture: int, H_w_s: np.ndarray, q_ctrl_rad: np.ndarray, p_s_mm: np.ndarray
    ) -> np.ndarray:
        """3×3 covariance (W, mm²) of the calibration and robot terms at the point p_s (S) of
        `posture`, cached per posture (pose, point and joints of its first measurement)."""
        cached = self._cache.get(posture)
        if cached is None:
            cached = self._cache[posture] = self._posture_cov_of(
                posture, np.asarray(H_w_s, float), q_ctrl_rad, p_s_mm
            )
        return cached

    def _posture_cov_of(
        self, posture: int, H_w_s: np.ndarray, q: np.ndarray, p_s: np.ndarray
    ) -> np.ndarray:
        C = self._robot_var * np.eye(3)
        if self.method == "posture":
            cov = self._pose_cov.get(str(posture))
            if cov is not None:
                xi = MultivariateGaussian(np.zeros(6), cov).from_standard(self._xi_z)
                C = C + _sym(np.cov(point_in_w(H_w_s, p_s, xi).T))
            return C
        cal = self._cal
        assert cal is not None
        if cal.covariance is None or self.method != "kinematic_compensated":
            return C
        from station.kinematics.identification import point_jacobian

        block = cal.covariance
        qm = cal.model.joints_from_controller(np.asarray(q, float)[None])
        p_f = transform_points(cal.H_f_s, p_s)
        J = point_jacobian(cal.model, cal.H_w_b, qm, p_f, tuple(block["parameters"]))[0]
        C = C + J @ np.array(block["matrix"]) @ J.T
        C = C + _pose_point_cov(H_w_s, p_s, np.array(block["handeye_s"]))
        if "fiducials_w_t" in block and self._H_w_t is not None:
            # H_w_b = H_w_t · H_t_b: a right perturbation of H_w_t moves the point p_t (T)
            p_t = transform_points(invert(self._H_w_t), transform_points(H_w_s, p_s))
            C = C + _pose_point_cov(self._H_w_t, p_t, np.array(block["fiducials_w_t"]))
        return np.asarray(C + block["model_error_mm"] ** 2 * np.eye(3))

    def sensor_cov(self, feature: Feature, quality: Mapping[str, Any]) -> np.ndarray:
        """3×3 covariance (W, mm²) of the vision's noise from the fits of the image."""
        n = np.asarray(feature.normal, float)
        P = np.outer(n, n)
        rms, used = quality.get("residual_rms_mm"), quality.get("points_used") or 0
        if feature.kind == "hole":
            plane_rms, stripes = quality.get("plane_rms_mm"), quality.get("stripe_points") or 0
            var_c = 2.0 * rms**2 / used if rms is not None and used else 0.0
            var_n = plane_rms**2 / stripes if plane_rms is not None and stripes else 0.0
            return var_c * (np.eye(3) - P) + var_n * P
        var_n = rms**2 / used if rms is not None and used else 0.0
        return var_n * P

    def feature(
        self,
        feature: Feature,
        H_w_s: np.ndarray,
        q_ctrl_rad: np.ndarray,
        result: Mapping[str, Any],
    ) -> dict[str, Any]:
        """{"U95_mm", "uncertainty"} for a measured feature result (None when not measured, or
        when the record's covariance cannot be used: logged, the measurement itself stands)."""
        if result.get("measured_w_mm") is None:
            return {"U95_mm": None, "uncertainty": None}
        try:
            return self._feature(feature, H_w_s, q_ctrl_rad, result)
        except (ValueError, KeyError, TypeError, np.linalg.LinAlgError) as exc:
            log.warning(
                "%s: no U95 (%s calibration of %s): %s", feature.name, self.method, self.robot, exc
            )
            return {"U95_mm": None, "uncertainty": None}

    def _feature(
        self,
        feature: Feature,
        H_w_s: np.ndarray,
        q_ctrl_rad: np.ndarray,
        result: Mapping[str, Any],
    ) -> dict[str, Any]:
        p_w = np.array(result["measured_w_mm"])
        p_s = transform_points(invert(np.asarray(H_w_s, float)), p_w)
        C_cal = self.posture_cov(feature.posture, H_w_s, q_ctrl_rad, p_s)
        C_sen = self.sensor_cov(feature, result.get("quality") or {})
        U = self.expanded(feature, C_cal + C_sen)
        return {
            "U95_mm": U,
            "uncertainty": {
                "along": "3D" if feature.kind == "hole" else "normal",
                "u_calibration_robot_mm": _along(feature, C_cal),
                "u_sensor_mm": _along(feature, C_sen),
                "lacks": list(self.lacks),
            },
        }

    def expanded(self, feature: Feature, C: np.ndarray) -> float:
        """U95 (mm) of a zero-mean normal error with covariance C (W), by Monte Carlo."""
        if feature.kind == "hole":
            w, v = np.linalg.eigh(_sym(C))
            E = self._z @ (v * np.sqrt(np.clip(w, 0.0, None))).T
            return float(np.quantile(np.linalg.norm(E, axis=1), 0.95))
        # e · n of a normal e is σ_n times a unit normal: the same draws, scaled
        n = np.asarray(feature.normal, float)
        return float(np.sqrt(max(n @ C @ n, 0.0)) * self._u95_standard)


def _along(feature: Feature, C: np.ndarray) -> float:
    """Standard uncertainty (mm): √trace for holes, along the normal for surface points."""
    if feature.kind == "hole":
        return float(np.sqrt(max(np.trace(C), 0.0)))
    n = np.asarray(feature.normal, float)
    return float(np.sqrt(max(n @ C @ n, 0.0)))


def _pose_point_cov(H_a_b: np.ndarray, p_b: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """3×3 covariance (frame a) of H_a_b · p_b for a right perturbation of H_a_b with `cov`."""
    x, y, z = np.asarray(p_b, float)
    J = np.hstack([-np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]), np.eye(3)])
    R = np.asarray(H_a_b, float)[:3, :3]
    return np.asarray(R @ J @ cov @ J.T @ R.T)
