"""Pure helpers of bench/paper_tables.py and bench/run_all.py; a slow smoke run of the tables."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bench import paper_tables as pt
from bench import run_all

ROOT = Path(__file__).resolve().parents[2]


def test_sigma_table_is_the_sample_sigma_per_axis() -> None:
    pts = {3: [np.array([0.0, 1.0, 2.0]), np.array([2.0, 1.0, 2.0]), np.array([4.0, 1.0, 5.0])]}
    s = pt.sigma_table(pts, (3, 8))
    assert np.allclose(s[3], [2.0, 0.0, np.std([2.0, 2.0, 5.0], ddof=1)])
    assert np.isnan(s[8]).all()  # no runs: no σ, not a zero


def test_axis_errors_and_max_abs() -> None:
    pts = {7: [np.array([1.0, 2.0, 3.0]), np.array([1.5, 1.0, 3.0])]}
    e = pt.axis_errors(pts, {7: np.array([1.0, 2.0, 3.2])}, (7,))
    assert np.allclose(e[7], [[0.0, 0.0, -0.2], [0.5, -1.0, -0.2]])
    assert pt.max_abs(e) == pytest.approx(1.0)
    assert np.isnan(pt.max_abs({8: np.full(3, np.nan)}))


def test_paper_figures_from_the_paper_tables() -> None:
    # table 4: feature 66 z, run 3: 1112.00 − 1111.82; table 5: feature 7 y, run 4
    per_axis, d3 = pt.paper_error_max(pt.PAPER_T4)
    assert per_axis == pytest.approx(0.18, abs=1e-9)
    assert d3 > per_axis
    assert pt.paper_error_max(pt.PAPER_T5)[0] == pytest.approx(0.53, abs=1e-9)
    assert pt.paper_sigma_max(pt.PAPER_T2, 0) == pytest.approx(0.07)
    assert pt.paper_sigma_max(pt.PAPER_T3, 1) == pytest.approx(0.13)


def test_world_without_switches_off_each_source() -> None:
    text = (ROOT / "config/sim/world.toml").read_text()
    off = pt.world_without(text, ("arm", "robot"))
    assert "\nsigma_mm = 0.0\n" in off
    assert off.count("encoder_sigma_deg = 0.0") == text.count("encoder_sigma_deg =")
    assert "relocation_sigma_mm = 0.035" in off  # a longer key with the same ending stays
    with pytest.raises(ValueError, match="noise source 'laser'"):
        pt.world_without(text, ("laser",))
    with pytest.raises(ValueError, match="sigma_per_mpe"):
        pt.world_without("seed = 1\n", ("tracker",))


def test_world_without_switches_a_truth_term_in_its_own_table_only() -> None:
    text = (ROOT / "config/sim/world.toml").read_text()
    off = pt.world_without(text, ("backlash",))
    assert off.count("enabled = false") == 1
    assert "[backlash]\n" in off
    assert off.split("[backlash]")[1].split("[")[0].count("false") == 1
    ideal = (ROOT / "config/sim/world_ideal.toml").read_text()
    assert "backlash" not in pt.present_sources(ideal)
    assert set(pt.present_sources(text)) == set(pt.NOISE_SOURCES)


def test_budget_cases() -> None:
    cases = pt.budget_worlds()
    assert cases["none"] == tuple(pt.NOISE_SOURCES)
    assert cases["without_tracker"] == ("tracker",)
    assert len(cases) == len(pt.NOISE_SOURCES) + 1


def test_figures_of_a_method_without_runs_are_none() -> None:
    figures = pt.figures_of("method2", None)
    assert "t5_error_max_mm_method2" in figures
    assert "floor_error_max_mm_method2" in figures
    assert set(figures.values()) == {None}


def test_layouts_name_the_missing_method() -> None:
    sigma = {i: np.array([0.01, 0.02, 0.03]) for i in pt.SIGMA_FEATURES}
    text = pt.format_sigma_table("T2", [("m1", sigma), ("m2", pt.NOT_AVAILABLE)])
    assert "0.030" in text
    assert "not available" in text
    assert len(text.splitlines()) == 3 + len(pt.SIGMA_FEATURES)
    cmm = pt.format_cmm_table("T5", pt.NOT_AVAILABLE, pt.PAPER_T5)
    assert "ours: not available in this build" in cmm
    assert "2532.520" in cmm


def test_replace_block_keeps_the_hand_written_text() -> None:
    text = "# Results\n\nhand-written\n"
    once = run_all.replace_block(text, "geometry", "| a | 1 |")
    assert once.startswith(text.rstrip())
    assert "| a | 1 |" in once
    twice = run_all.replace_block(once + "\nmore hand-written\n", "geometry", "| a | 2 |")
    assert "| a | 1 |" not in twice
    assert "| a | 2 |" in twice
    assert "hand-written" in twice
    assert "more hand-written" in twice


def test_run_all_figures_and_scripts() -> None:
    assert run_all.figures_of({"figures": {"a": 1.0}, "machine": {}}) == {"a": 1.0}
    assert run_all.figures_of({"a": 2.0, "_details": {}}) == {"a": 2.0}
    assert run_all.format_value(None) == run_all.NOT_AVAILABLE
    scripts = run_all.bench_scripts()
    assert "paper_tables" in scripts
    assert "geometry" in scripts
    assert not {"common", "harness", "run_all"} & set(scripts)


@pytest.mark.slow
def test_paper_tables_smoke(tmp_path: Path) -> None:
    out = tmp_path / "paper.json"
    subprocess.run(
        [sys.executable, "-m", "bench.paper_tables", "--repeats", "5", "--loads", "2"]
        + ["--no-budget", "--json", str(out)],
        cwd=ROOT,
        check=True,
        timeout=600,
        capture_output=True,
    )
    figures = json.loads(out.read_text())["figures"]
    assert 0 < figures["t2_sigma_max_mm_method1"] < figures["t3_sigma_max_mm_method1"]
    assert figures["all_features_measured_method1"] == 69
    assert figures["t4_error_max_mm_method1"] < 0.5


def test_a_pass_with_nothing_measured_gives_none_not_a_crash() -> None:
    raw = {
        "t2": {7: np.array([0.01, 0.02])},
        "t3": {7: np.array([0.03])},
        "cmm_errors": {7: np.zeros((2, 3))},
        "all_errors": [0.1, 0.3],
        "hole_errors": [0.1, 0.3],
        "surface_errors": [],
        "all_floor_errors": [],
        "t2_floor": {},
        "t3_floor": {},
        "t3_truth": {},
        "cmm_floor_errors": {},
        "calibration_s": 3.0,
    }
    figures = pt.figures_of("method1", raw)
    assert figures["all_error_max_mm_method1"] == 0.3
    assert figures["surface_error_max_mm_method1"] is None
    assert figures["floor_error_median_mm_method1"] is None
    assert figures["floor_t4_error_max_mm_method1"] is None
