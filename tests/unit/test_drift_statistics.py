"""Drift statistics: the drift from the reference, its uncertainty, the alarm rule."""

import numpy as np
import pytest

from station.quality.drift import Centre, DriftError, DriftSettings, alarm_due, drift, flagged

S = DriftSettings(threshold_mm=0.06, consecutive=2)


def test_a_shift_is_the_drift_and_its_uncertainty_comes_from_the_scatter():
    rng = np.random.default_rng(1)
    ref = Centre.of(rng.normal(0.0, 0.02, (5, 3)) + [100.0, 200.0, 300.0])
    check = Centre.of(rng.normal(0.0, 0.02, (5, 3)) + [100.1, 200.0, 300.0])
    d = drift(check, ref, S)
    assert d.drift_mm == pytest.approx(np.linalg.norm(check.mean_mm - ref.mean_mm))
    assert d.drift_mm == pytest.approx(0.1, abs=0.05)
    assert d.beyond
    # u of the length along x: about 0.02 * sqrt(2/5)
    assert 0.004 < d.u_mm < 0.03


def test_the_same_points_have_no_drift():
    P = [[1.0, 2.0, 3.0], [1.01, 2.0, 3.0], [0.99, 2.0, 3.0]]
    d = drift(Centre.of(P), Centre.of(P), S)
    assert d.drift_mm == 0.0
    assert not d.beyond
    assert d.u_mm > 0


def test_the_alarm_comes_once_after_consecutive_beyond_checks():
    hist = [False, True, False, True, True, True, False, True, True]
    due = [alarm_due(hist[: i + 1], S) for i in range(len(hist))]
    assert due == [False, False, False, False, True, False, False, False, True]
    assert flagged(hist[:6], S)
    assert not flagged(hist[:7], S)
    one = DriftSettings(0.06, consecutive=1)
    assert alarm_due([True], one)
    assert not alarm_due([True, True], one)


@pytest.mark.parametrize(
    ("points", "match"),
    [([[1.0, 2.0]], "n × 3"), ([], "n × 3"), ([[1.0, 2.0, np.nan]], "not finite")],
)
def test_bad_points_are_refused(points, match):
    with pytest.raises(DriftError, match=match):
        Centre.of(points)


def test_bad_settings_are_refused():
    with pytest.raises(DriftError, match="threshold_mm"):
        DriftSettings(0.0)
    with pytest.raises(DriftError, match="consecutive"):
        DriftSettings(0.1, consecutive=0)
