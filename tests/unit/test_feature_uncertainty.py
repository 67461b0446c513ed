"""Per-feature U95 through the chain: terms, frames, what a record lacks, old records."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from station.features import Feature
from station.geometry import transform_points
from station.quality.feature_uncertainty import RP_PER_SIGMA, ChainUncertainty

# sensor 205 mm above the point, looking down: z of S = −z of W
H_W_S = np.array(
    [[1.0, 0.0, 0.0, 100.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 205.0], [0, 0, 0, 1.0]]
)
Q = np.zeros(6)


def feature(kind: str) -> Feature:
    extra: dict[str, Any] = {"diameter_mm": 10.0} if kind == "hole" else {}
    return Feature(
        id=1,
        name="F001",
        kind=kind,
        robot="r1",
        posture=3,
        nominal_mm=(100.0, 0.0, 0.0),
        normal=(0.0, 0.0, 1.0),
        tolerance_mm=0.5,
        normal_tolerance_mm=0.5,
        **extra,
    )


def posture_record(cov: np.ndarray | None) -> dict[str, Any]:
    rec: dict[str, Any] = {
        "method": "posture",
        "robots": {"r1": {"postures": {"3": {"H_w_s": H_W_S.tolist()}}}},
    }
    if cov is not None:
        rec["covariance"] = {"schema": 1, "robots": {"r1": {"postures": {"3": cov.tolist()}}}}
    return rec


def result(quality: dict[str, Any]) -> dict[str, Any]:
    return {"measured_w_mm": [100.0, 0.0, 0.0], "quality": quality}


def test_surface_point_u95_is_1_96_sigma_along_the_normal() -> None:
    # translation σ 0.03 mm along z of S (the normal), 0.1 mm across: only the former counts
    cov = np.diag([0.0, 0.0, 0.0, 0.1**2, 0.1**2, 0.03**2])
    cu = ChainUncertainty("r1", posture_record(cov), repeatability_mm=None)
    out = cu.feature(
        feature("surface"), H_W_S, Q, result({"residual_rms_mm": 0.02, "points_used": 100})
    )
    sigma = math.hypot(0.03, 0.02 / 10)
    assert out["U95_mm"] == pytest.approx(1.96 * sigma, rel=0.03)
    assert out["uncertainty"]["along"] == "normal"
    assert out["uncertainty"]["lacks"] == ["sensor_calibration", "robot_repeatability"]


def test_rotation_of_the_pose_moves_the_point_by_its_lever_arm() -> None:
    # 1 mrad about x of S at 205 mm: 0.205 mm along y of S (in the sheet plane, W y)
    cov = np.diag([1e-6, 0.0, 0.0, 0.0, 0.0, 0.0])
    cu = ChainUncertainty("r1", posture_record(cov), repeatability_mm=None)
    hole = cu.feature(feature("hole"), H_W_S, Q, result({}))
    assert hole["U95_mm"] == pytest.approx(1.96 * 0.205, rel=0.03)  # one axis: |e| is |N|
    # along the normal only the second order remains: 205 mm · θ²/2 with θ ≈ 2 mrad
    assert cu.feature(feature("surface"), H_W_S, Q, result({}))["U95_mm"] < 1e-3


def test_hole_u95_is_the_95_quantile_of_the_3d_error() -> None:
    rp = 0.07
    cu = ChainUncertainty("r1", posture_record(np.zeros((6, 6))), repeatability_mm=rp)
    out = cu.feature(feature("hole"), H_W_S, Q, result({}))
    # method 1: the robot's scatter at calibration and at measurement, 2σ² per axis;
    # |e| of an isotropic 3D normal: Maxwell, 95 % quantile 2.7955 σ
    sigma = math.sqrt(2.0) * rp / RP_PER_SIGMA
    assert out["U95_mm"] == pytest.approx(2.7955 * sigma, rel=0.03)
    assert out["uncertainty"]["lacks"] == ["sensor_calibration"]


def test_hole_sensor_noise_from_the_fits_of_the_image() -> None:
    cu = ChainUncertainty("r1", posture_record(np.zeros((6, 6))), repeatability_mm=None)
    q = {"residual_rms_mm": 0.05, "points_used": 50, "plane_rms_mm": 0.0, "stripe_points": 0}
    out = cu.feature(feature("hole"), H_W_S, Q, result(q))
    sigma = 0.05 * math.sqrt(2 / 50)  # per in-plane axis; |e| in a plane: Rayleigh
    assert out["U95_mm"] == pytest.approx(sigma * math.sqrt(-2 * math.log(0.05)), rel=0.03)


def test_record_without_covariance_loads_and_says_what_it_lacks() -> None:
    cu = ChainUncertainty("r1", posture_record(None), repeatability_mm=0.07)
    out = cu.feature(feature("surface"), H_W_S, Q, result({}))
    assert "calibration" in out["uncertainty"]["lacks"]
    assert out["U95_mm"] > 0  # the robot term is still there
    assert cu.feature(feature("hole"), H_W_S, Q, {"measured_w_mm": None}) == {
        "U95_mm": None,
        "uncertainty": None,
    }


def test_posture_term_is_computed_once_per_posture() -> None:
    cu = ChainUncertainty("r1", posture_record(np.eye(6) * 1e-6), repeatability_mm=0.07)
    f = feature("hole")
    first = cu.posture_cov(3, H_W_S, Q, np.array([0.0, 0.0, 205.0]))
    again = cu.posture_cov(3, H_W_S, Q, np.array([5.0, 5.0, 200.0]))
    assert again is first
    p_s = transform_points(np.linalg.inv(H_W_S), np.array(f.nominal_mm))
    assert np.allclose(p_s, [0.0, 0.0, 205.0])


def kinematic_record(block: dict[str, Any] | None) -> dict[str, Any]:
    from pathlib import Path

    from station.calibration.method2 import Method2Calibration
    from station.kinematics import load_robot_model

    model = load_robot_model(Path(__file__).resolve().parents[2] / "config/robots/up50n.toml")
    H_f_s = np.eye(4)
    H_f_s[:3, 3] = [0.0, 60.0, 100.0]
    cal = Method2Calibration("r1", np.eye(4), H_f_s, model, "identified", covariance=block)
    return {"method": "kinematic_compensated", "robots": {"r1": {"calibration": cal.to_dict()}}}


def test_method2c_parameter_covariance_and_model_error() -> None:
    # a link length (translation along a local axis): the point moves 1:1 along it
    block = {
        "schema": 1,
        "parameters": ["U.a_mm"],
        "matrix": [[0.1**2]],
        "handeye_s": np.zeros((6, 6)).tolist(),
        "model_error_mm": 0.0,
    }
    q = np.radians([10.0, -20.0, 10.0, 0.0, -30.0, 0.0])
    rec = kinematic_record(block)
    cu = ChainUncertainty("r1", rec, repeatability_mm=0.07)
    from station.calibration.methods import pose_source

    H_w_s = pose_source("r1", rec)(3, q)
    res = {"measured_w_mm": transform_points(H_w_s, np.array([0.0, 0.0, 205.0])).tolist()}
    hole = cu.feature(feature("hole"), H_w_s, q, res)
    assert hole["U95_mm"] == pytest.approx(1.96 * 0.1, rel=0.03)  # 2c: repeatability not added
    assert hole["uncertainty"]["lacks"] == ["sensor_calibration"]
    iso = ChainUncertainty(
        "r1", kinematic_record({**block, "matrix": [[0.0]], "model_error_mm": 0.05}), 0.07
    )
    assert iso.feature(feature("hole"), H_w_s, q, res)["U95_mm"] == pytest.approx(
        2.7955 * 0.05, rel=0.03
    )
    old = ChainUncertainty("r1", kinematic_record(None), repeatability_mm=0.07)
    assert "calibration" in old.feature(feature("hole"), H_w_s, q, res)["uncertainty"]["lacks"]


def test_a_covariance_that_cannot_be_used_gives_no_u95_not_a_failed_measurement() -> None:
    rec = posture_record(np.eye(6))
    rec["covariance"]["robots"]["r1"]["postures"]["3"] = [[1.0, 2.0], [3.0, 4.0]]
    cu = ChainUncertainty("r1", rec, repeatability_mm=0.07)
    assert cu.feature(feature("hole"), H_W_S, Q, result({})) == {
        "U95_mm": None,
        "uncertainty": None,
    }
