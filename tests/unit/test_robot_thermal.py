"""Thermal compensation of a robot's calibration: the link scaling, the statement every result
carries, and the setup that measures with it (station.kinematics.thermal,
station.calibration.robot_thermal, RobotSetup.at)."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest

from station.api.models import CalibrationMethod
from station.assembly import RobotSetup
from station.calibration.instruments import Instruments
from station.calibration.method2 import Method2Calibration
from station.calibration.methods import KinematicRecord, Method
from station.calibration.robot_thermal import RobotThermal, record_temperature, robot_thermal
from station.config import ConfigError
from station.geometry import from_rpy
from station.kinematics import fk_batch, load_robot_model
from station.kinematics.errors import KinematicsError
from station.kinematics.model_config import load_robot_config
from station.kinematics.thermal import grown, link_scale
from station.quality.thermal import Temperatures

UP50N = Path(__file__).resolve().parents[2] / "config" / "robots" / "up50n.toml"
ALPHA = 12.0e-6


@pytest.fixture(scope="module")
def model():
    return load_robot_model(UP50N)


def _joints(model, n=20, seed=3):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.5 * model.q_min_rad, 0.5 * model.q_max_rad, (n, model.n_joints))


def _calibration(model) -> Method2Calibration:
    H_w_b = from_rpy(0.01, -0.02, 0.3, np.array([1500.0, -800.0, 200.0]))
    H_f_s = from_rpy(0.0, 0.1, 0.0, np.array([0.0, 20.0, 150.0]))
    return Method2Calibration("r3", H_w_b, H_f_s, model, "identified")


def _record(model, cell_c: float | None = 20.0) -> dict:
    return {
        "method": "kinematic_compensated",
        "robots": {"r3": {"calibration": _calibration(model).to_dict()}},
        "temperature": record_temperature(cell_c, cell_c),
    }


def test_link_scale_is_the_linear_expansion_between_the_two_temperatures():
    assert link_scale(ALPHA, 22.5, 20.0) == pytest.approx(1.0 + 2.5 * ALPHA, rel=1e-15)
    assert link_scale(ALPHA, 19.0, 21.0) == pytest.approx(1.0 - 2.0 * ALPHA, rel=1e-15)
    assert link_scale(0.0, 30.0, 20.0) == 1.0
    for bad in (-1e-6, 1e-4, float("nan")):
        with pytest.raises(KinematicsError, match="expansion_per_c"):
            link_scale(bad, 21.0, 20.0)
    with pytest.raises(KinematicsError, match="t_c"):
        link_scale(ALPHA, float("inf"), 20.0)


def test_grown_scales_every_flange_position_about_the_base_and_no_rotation(model):
    Q = _joints(model)
    s = 1.0 + 3.0 * ALPHA
    H0, H1 = fk_batch(model, Q), fk_batch(grown(model, s), Q)
    assert np.allclose(H1[:, :3, :3], H0[:, :3, :3], atol=1e-14)
    assert np.allclose(H1[:, :3, 3], s * H0[:, :3, 3], atol=1e-9)
    # what a UP50N's flange moves by over 3 K: tens of µm at its reach
    moved = np.linalg.norm(H1[:, :3, 3] - H0[:, :3, 3], axis=1)
    assert 0.01 < moved.max() < 0.1
    g = grown(model, s)
    assert np.array_equal(g.alpha_rad, model.alpha_rad)
    assert np.array_equal(g.theta_offset_rad, model.theta_offset_rad)
    assert np.allclose(g.a_mm, s * model.a_mm)
    assert np.allclose(g.d_mm, s * model.d_mm)
    with pytest.raises(KinematicsError, match="scale"):
        grown(model, 0.0)


def test_a_kinematic_calibration_is_brought_to_the_cell_temperature(model):
    th = robot_thermal("r3", _record(model, 20.0), True, ALPHA, "steel")
    assert th.calibrated_c == 20.0
    assert th.why_not(22.0) is None
    cal = th.at(22.0)
    assert cal is not None
    Q = _joints(model, 5)
    before, after = _calibration(model).H_w_s(Q), cal.H_w_s(Q)
    s = 1.0 + 2.0 * ALPHA
    p_b_f = fk_batch(model, model.joints_from_controller(Q))[:, :3, 3]
    R_w_b = _calibration(model).H_w_b[:3, :3]
    expected = (s - 1.0) * p_b_f @ R_w_b.T  # the flange's growth, in W
    assert np.allclose(after[:, :3, 3] - before[:, :3, 3], expected, atol=1e-9)
    assert np.allclose(after[:, :3, :3], before[:, :3, :3], atol=1e-14)
    st = th.statement(22.0)
    assert st["compensated"] is True
    assert st["reason"] is None
    assert st["link_scale"] == pytest.approx(s)
    assert st["calibrated_cell_c"] == 20.0
    assert st["cell_c"] == 22.0
    assert "not estimated" in st["joint_zero_drift"]


@pytest.mark.parametrize(
    ("thermal", "cell_c", "why"),
    [
        (dict(enabled=False), 22.0, "compensate_robots = false"),
        (dict(kinematic=None), 22.0, "method 1"),
        (dict(expansion_per_c=None), 22.0, "no link_expansion_per_c"),
        (dict(calibrated_c=None), 22.0, "no cell temperature"),
        ({}, None, "no valid cell temperature"),
        ({}, 80.0, "outside"),
        ({}, float("nan"), "outside"),
    ],
)
def test_why_a_calibration_is_not_compensated(model, thermal, cell_c, why):
    base = dict(
        robot="r3",
        enabled=True,
        expansion_per_c=ALPHA,
        source="steel",
        calibrated_c=20.0,
        kinematic=_calibration(model),
    )
    th = RobotThermal(**{**base, **thermal})
    assert why in (th.why_not(cell_c) or "")
    assert th.at(cell_c) is None
    st = th.statement(cell_c)
    assert st["compensated"] is False
    assert st["link_scale"] is None
    assert why in st["reason"]


def test_a_record_without_a_temperature_or_of_method_1(model):
    old = _record(model)
    del old["temperature"]
    assert robot_thermal("r3", old, True, ALPHA, "steel").calibrated_c is None
    posture = {"method": "posture", "robots": {"r1": {"postures": {}}}, "temperature": {}}
    assert robot_thermal("r1", posture, True, ALPHA, "steel").kinematic is None
    half = record_temperature(20.0, None)
    assert half["cell_c"] is None
    assert half["start_c"] == 20.0
    assert record_temperature(20.0, 20.5)["cell_c"] == pytest.approx(20.25)


def test_the_setup_measures_with_the_compensated_calibration_and_says_so(model):
    cal = _calibration(model)
    th = robot_thermal("r3", _record(model, 20.0), True, ALPHA, "steel")
    setup = RobotSetup(
        None,  # type: ignore[arg-type]  # no drivers: the poses only
        None,  # type: ignore[arg-type]
        lambda _p, q: cal.H_w_s(q),
        {"method": "kinematic_compensated", "id": 7},
        thermal=th,
    )
    warm = setup.at(Temperatures(cell_c=23.0, body_c=None))
    q = model.joints_to_controller(_joints(model, 1)[0])
    expected = th.at(23.0)
    assert expected is not None
    assert warm.poses is not None
    assert np.allclose(warm.poses(1, q), expected.H_w_s(q))
    assert not np.allclose(warm.poses(1, q), cal.H_w_s(q), atol=1e-3, rtol=0)
    assert warm.calibration is not None
    assert warm.calibration["id"] == 7
    assert warm.calibration["thermal"]["compensated"] is True
    assert setup.calibration == {"method": "kinematic_compensated", "id": 7}  # not changed
    no_plc = setup.at(Temperatures(None, None))
    assert no_plc.poses is setup.poses
    assert no_plc.calibration is not None
    assert no_plc.calibration["thermal"]["compensated"] is False


def test_the_robot_file_states_the_links_expansion_with_its_source(tmp_path):
    section = load_robot_config(UP50N).robot
    assert section.link_expansion_per_c == ALPHA
    assert "EN 1993-1-1" in section.link_expansion_source
    text = UP50N.read_text().replace("link_expansion_source = ", "# link_expansion_source = ")
    bad = tmp_path / "up50n.toml"
    bad.write_text(text)
    with pytest.raises(ConfigError, match="link_expansion_source"):
        load_robot_config(bad)


def test_a_calibration_record_stores_the_cell_temperature_it_was_taken_at():
    readings = iter([20.0, 20.4])

    async def cell_c() -> float | None:
        return next(readings)

    async def procedure(_proc, _ins, _cell, robots):
        return {"method": "kinematic", "robots": {r: {"calibration": {}} for r in robots}}

    m = Method(CalibrationMethod.KINEMATIC, procedure, KinematicRecord, lambda *_: None)  # type: ignore[arg-type]
    ins = Instruments(tracker=None, arm=None, cameras={}, motion={}, cell_temperature=cell_c)  # type: ignore[arg-type]
    record = asyncio.run(m.run(None, ins, None, ["r3"]))  # type: ignore[arg-type]
    assert record["temperature"]["cell_c"] == pytest.approx(20.2)
    assert record["temperature"]["start_c"] == 20.0
    assert record["temperature"]["end_c"] == 20.4
    assert "register 30" in record["temperature"]["source"]
    ins = Instruments(tracker=None, arm=None, cameras={}, motion={})  # type: ignore[arg-type]
    record = asyncio.run(m.run(None, ins, None, ["r3"]))  # type: ignore[arg-type]
    assert record["temperature"]["cell_c"] is None
