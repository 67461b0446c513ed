"""Results at 20 °C: the body's growth about the fixed point undone, every result stating it."""

import numpy as np
import pytest

from station.features import Feature
from station.measurement import at_reference, compare, not_measured
from station.quality.thermal import Compensation, Temperatures

STEEL = 11.5e-6
COMP = Compensation(True, STEEL, (0.0, 0.0, 0.0))


def hole(nominal=(4000.0, 0.0, 500.0), tolerance=0.1) -> Feature:
    return Feature(
        id=7,
        name="F007",
        kind="hole",
        nominal_mm=nominal,
        normal=(0.0, 0.0, 1.0),
        diameter_mm=10.0,
        tolerance_mm=tolerance,
        normal_tolerance_mm=tolerance,
        robot="r1",
        posture=1,
    )


def test_a_grown_point_comes_back_to_its_20c_place():
    p20 = np.array([4000.0, -800.0, 900.0])
    grown = p20 * (1 + STEEL * 3.0)  # 3 K warmer, the fixed point at the origin
    assert np.allclose(COMP.to_reference(grown, 23.0), p20, atol=1e-9)
    # about another fixed point
    c = np.array([1000.0, 0.0, 200.0])
    comp = Compensation(True, STEEL, tuple(c))
    grown_c = c + (p20 - c) * (1 + STEEL * 3.0)
    assert np.allclose(comp.to_reference(grown_c, 23.0), p20, atol=1e-9)
    # at the reference temperature nothing changes
    assert np.allclose(COMP.to_reference(p20, 20.0), p20)


def test_a_feature_nok_at_body_temperature_is_ok_at_20c():
    f = hole()
    grown = np.array(f.nominal_mm) * (1 + STEEL * 3.0)  # 0.138 mm at x = 4000 mm
    raw = compare(f, grown)
    assert raw["status"] == "NOK"
    out = at_reference(raw, f, COMP, Temperatures(cell_c=21.0, body_c=23.0))
    assert out["status"] == "OK"
    assert out["temperature"]["compensated"] is True
    assert out["temperature"]["body_c"] == 23.0
    assert np.allclose(out["measured_at_body_w_mm"], grown)
    assert np.linalg.norm(out["deviation_w_mm"]) < 1e-9


@pytest.mark.parametrize(
    ("comp", "temps", "reason"),
    [
        (Compensation(False, STEEL, (0, 0, 0)), Temperatures(21.0, 23.0), "compensation off"),
        (COMP, Temperatures(21.0, None), "no valid body temperature"),
        (COMP, Temperatures(21.0, 80.0), "outside"),
    ],
)
def test_an_uncompensated_result_says_why_and_keeps_its_point(comp, temps, reason):
    f = hole()
    raw = compare(f, np.array(f.nominal_mm) + 0.05)
    out = at_reference(raw, f, comp, temps)
    assert out["temperature"]["compensated"] is False
    assert reason in out["temperature"]["reason"]
    assert out["measured_w_mm"] == raw["measured_w_mm"]
    assert "measured_at_body_w_mm" not in out


def test_a_feature_not_measured_states_the_temperature_uncompensated():
    out = at_reference(not_measured(hole(), "no hole"), hole(), COMP, Temperatures(20.5, 21.0))
    assert out["temperature"] == {**out["temperature"], "compensated": False, "body_c": 21.0}
    assert out["status"] == "NOT_MEASURED"


def test_bad_settings_are_refused_naming_the_field():
    with pytest.raises(ValueError, match="expansion_per_c"):
        Compensation(True, -1e-6, (0, 0, 0))
    with pytest.raises(ValueError, match="fixed_point_w_mm"):
        Compensation(True, STEEL, (0, 0))
