"""bench/bench_study.py's figures from a study record (the station run itself is the bench)."""

from __future__ import annotations

import math

import pytest

from bench.bench_study import figures, rp_of_holes
from station.quality.feature_uncertainty import RP_PER_SIGMA


def row(name: str, sigma: float | None, cgk: float | None = None, error: str | None = None):
    measured = error is None
    return {
        "characteristic": name,
        "sigma_mm": sigma if measured else None,
        "cg": 0.2 * 2.0 / (6 * sigma) if measured and sigma else None,
        "cgk": cgk,
        "pct_grr": 100 * 6 * sigma / 2.0 if measured and sigma else None,
        "error": error,
    }


RECORD = {
    "max_sigma_mm": 0.02,
    "rows": [
        row("F001.X", 0.01),
        row("F001.Y", 0.02),
        row("F001.Z", 0.02),
        row("F001.N", 0.005),
        row("F002.N", 0.03),
        row("F009.X", None, error="not measured in run-001"),
    ],
}


def test_figures_are_over_the_characteristics_measured_in_every_run():
    f = figures("repeatability", RECORD, 12.0)
    assert f["repeatability_sigma_max_mm"] == 0.03
    assert f["repeatability_sigma_median_mm"] == 0.02
    assert f["repeatability_sigma_xyz_max_mm"] == 0.02
    assert f["repeatability_cg_min"] == pytest.approx(0.4 / (6 * 0.03))
    assert f["repeatability_pct_grr_max"] == pytest.approx(9.0)
    assert f["repeatability_characteristics"] == 5
    assert f["repeatability_unmeasured"] == 1
    assert f["repeatability_paper_sigma_mm"] == 0.07
    assert "repeatability_cgk_min" not in f  # null everywhere: no reference value


def test_rp_is_iso_9283_of_the_holes_scatter():
    # 3.62 σ per axis of an isotropic scatter, σ² the mean over the holes' x, y, z
    assert rp_of_holes(RECORD) == pytest.approx(
        RP_PER_SIGMA * math.sqrt((0.01**2 + 2 * 0.02**2) / 3)
    )


def test_a_study_with_nothing_measured_is_an_error():
    empty = {"max_sigma_mm": None, "rows": [row("F001.X", None, error="not measured")]}
    with pytest.raises(RuntimeError, match="no characteristic measured"):
        figures("reproducibility", empty, 1.0)
    with pytest.raises(RuntimeError, match="no hole's x, y, z"):
        rp_of_holes(empty)
