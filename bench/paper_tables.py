"""The paper's tables 2-5 (section 6) on the simulated station, beside the paper's values.

Run: .venv/bin/python -m bench.paper_tables [--repeats 15] [--loads 15] [--no-budget]
     [--budget-methods method1 method2 method2c] [--budget-only] [--world config/sim/world.toml]
     [--json PATH]

Every calibration method this build offers (`station.calibration.methods.METHODS`: "posture" =
method 1, "kinematic" = method 2, "kinematic_compensated" = method 2c) is calibrated through
`BenchStation.calibrate` (guided procedure, real drivers, sim devices, calibration store) and
then measures one body type (one VIN: the same body deviations on every load) through the
daemon's cycle:
- table 2 (no relocation): one load, `--repeats` measurements while the body stays clamped
  (`BenchStation.measure_clamped`); the first is the full cycle over every feature (the
  `all_error_max_mm_<method>` pass), the others cover the table features only;
- table 3 (relocated): that first measurement plus `--loads` − 1 further loads of the same VIN,
  one cycle each (the world relocates the body with fixture noise on every load);
- tables 4-5: the first five measurements of table 2 for features 7, 62, 66 against the truth of
  the clamped body (the CMM row).
σ: sample standard deviation (ddof 1) of the measured x, y, z in W. Error figures: tables 4-5
per axis, |measured − CMM| (the paper's ± figures read that way: its own tables give 0.18 mm for
method 1 and 0.53 mm for method 2), plus the 3D error; all features: `harness.feature_errors`
(3D for holes, along the true normal for surface points; `hole_error_*` and `surface_error_*`
keep the two apart).

The floor (`floor_*` keys): the same runs, the same images and robot stops, with the vision
replaced by the truth: each feature's true centre is taken into S with the true sensor pose at
the capture (robot repeatability included) and mapped into W with the active calibration's pose
for that posture and the joints read. Truth-fed: the measurement vision only. Not truth-fed: the
calibration (tracker, arm and the sensor's sphere images during calibration, and the method's
model), the robot's repeatability and the fixture's relocation. So floor = calibration + robot +
fixture; full − floor = what the measurement vision adds.

The error budget (`budget_*` keys, skip with `--no-budget`): per method, one calibration and one
all-features pass in the world with error sources switched off: `none` (every source of
NOISE_SOURCES the world file has off: instrument noise and systematics, robot repeatability,
key re-mount, fixture relocation, artefacts off their certificates, and the robot truth terms
outside the model: what is left is the software, the model and the terms it models), then
`without_<source>` with that one source off and every other on (the drop from the full figure
is that source's share). The camera's image noise stays on in every case.
A method that is not in METHODS, or whose calibration fails, gets null figures and its reason.
"""

from __future__ import annotations

import asyncio
import logging
import re
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from bench.common import parser, report
from bench.harness import ROOT, BenchStation, feature_errors
from drivers.errors import DeviceError
from sim_devices.cell import vin
from station.calibration.errors import CalibrationError
from station.calibration.methods import METHODS
from station.quality.gauge import axis_sigma

# (runner method, key suffix, label) in the paper's order; 2c is ours (the paper's "needs model
# error compensation").
METHOD_KEYS = (
    ("posture", "method1", "method 1 (measuring posture)"),
    ("kinematic", "method2", "method 2 (kinematic model)"),
    ("kinematic_compensated", "method2c", "method 2c (compensated kinematic model)"),
)
SIGMA_FEATURES = (3, 8, 18, 32, 33, 38, 63, 67)
CMM_FEATURES = (7, 62, 66)
TABLE_FEATURES = SIGMA_FEATURES + CMM_FEATURES
CMM_RUNS = 5

# The paper's table 2 and 3: feature -> ((σx, σy, σz) method 1, (σx, σy, σz) method 2), mm.
PAPER_T2 = {
    3: ((0.07, 0.03, 0.02), (0.07, 0.03, 0.02)),
    8: ((0.02, 0.01, 0.03), (0.02, 0.02, 0.03)),
    18: ((0.02, 0.02, 0.07), (0.02, 0.02, 0.07)),
    32: ((0.02, 0.03, 0.02), (0.02, 0.03, 0.02)),
    33: ((0.02, 0.02, 0.05), (0.02, 0.02, 0.05)),
    38: ((0.02, 0.04, 0.07), (0.02, 0.04, 0.07)),
    63: ((0.06, 0.02, 0.02), (0.06, 0.02, 0.02)),
    67: ((0.03, 0.03, 0.03), (0.03, 0.03, 0.03)),
}
PAPER_T3 = {
    3: ((0.12, 0.07, 0.10), (0.12, 0.07, 0.10)),
    8: ((0.03, 0.02, 0.04), (0.03, 0.02, 0.04)),
    18: ((0.09, 0.04, 0.06), (0.09, 0.04, 0.06)),
    32: ((0.05, 0.06, 0.05), (0.05, 0.06, 0.05)),
    33: ((0.11, 0.05, 0.07), (0.10, 0.05, 0.07)),
    38: ((0.04, 0.13, 0.09), (0.04, 0.13, 0.09)),
    63: ((0.11, 0.06, 0.06), (0.11, 0.06, 0.06)),
    67: ((0.06, 0.09, 0.08), (0.06, 0.09, 0.08)),
}
# Tables 4 (method 1) and 5 (method 2): five measurements per feature, and the CMM row, mm.
PAPER_CMM = {
    7: (2532.52, -558.73, 1178.06),
    62: (175.44, 499.91, 704.54),
    66: (1046.95, 589.35, 1111.82),
}
PAPER_T4 = {
    7: [
        (2532.44, -558.65, 1178.21),
        (2532.43, -558.68, 1178.21),
        (2532.47, -558.69, 1178.17),
        (2532.43, -558.69, 1178.14),
        (2532.44, -558.64, 1178.21),
    ],
    62: [
        (175.39, 500.00, 704.66),
        (175.38, 499.93, 704.68),
        (175.35, 500.01, 704.68),
        (175.38, 499.96, 704.70),
        (175.38, 499.98, 704.64),
    ],
    66: [
        (1047.00, 589.252, 1111.96),
        (1047.04, 589.25, 1111.934),
        (1047.01, 589.26, 1112.00),
        (1047.03, 589.29, 1111.96),
        (1047.05, 589.28, 1111.92),
    ],
}
PAPER_T5 = {
    7: [
        (2532.31, -558.24, 1177.70),
        (2532.34, -558.23, 1177.71),
        (2532.30, -558.27, 1177.70),
        (2532.34, -558.20, 1177.71),
        (2532.34, -558.22, 1177.77),
    ],
    62: [
        (175.28, 500.06, 704.90),
        (175.26, 500.08, 704.93),
        (175.26, 500.07, 704.94),
        (175.25, 500.01, 704.89),
        (175.25, 500.08, 704.89),
    ],
    66: [
        (1047.27, 589.48, 1112.22),
        (1047.25, 589.45, 1112.18),
        (1047.28, 589.48, 1112.23),
        (1047.25, 589.45, 1112.26),
        (1047.24, 589.47, 1112.24),
    ],
}
NOT_AVAILABLE = "not available in this build"
# Error budget: the world's error sources and the world-file lines that switch each off, as
# (table header or None for every table, key, value). Noise first (the tracker's σ must stay
# positive in the world config: 1e-9 of the MPE is off), then the truth terms outside the
# estimators' model (config/sim/world.toml; absent from the ideal-model world).
NOISE_SOURCES: dict[str, tuple[tuple[str | None, str, str], ...]] = {
    "tracker": ((None, "sigma_per_mpe", "1e-9"),),
    "arm": ((None, "sigma_mm", "0.0"),),
    "robot": ((None, "encoder_sigma_deg", "0.0"), (None, "hidden_sigma_deg", "0.0")),
    "mount": ((None, "mount_repeatability_mm", "0.0"), (None, "mount_repeatability_deg", "0.0")),
    "fixture": ((None, "relocation_sigma_mm", "0.0"), (None, "relocation_sigma_deg", "0.0")),
    "transmission": (("[transmission_error]", "enabled", "false"),),
    "backlash": (("[backlash]", "enabled", "false"),),
    "bending": (("[link_bending]", "enabled", "false"),),
    "thermal": (("[thermal]", "enabled", "false"),),
    "tracker_systematics": (("[tracker_systematics]", "enabled", "false"),),
    "arm_systematics": (("[arm_systematics]", "enabled", "false"),),
    "artefacts": (("[artefact_truth]", "enabled", "false"),),
}

Points = dict[int, list[np.ndarray]]
"""Per feature id, the measured positions in W (mm), one per run."""


# --- pure helpers -----------------------------------------------------------------------------


def sigma_table(points: Points, ids: tuple[int, ...]) -> dict[int, np.ndarray]:
    """Per feature, the sample σ (ddof 1) of x, y, z over its runs (mm, the gauge study's
    `axis_sigma`); NaN with < 2 runs."""
    out = {}
    for i in ids:
        runs = points.get(i, [])
        out[i] = axis_sigma(runs, f"feature {i}") if len(runs) >= 2 else np.full(3, np.nan)
    return out


def axis_errors(
    points: Points, truth_w_mm: dict[int, np.ndarray], ids: tuple[int, ...]
) -> dict[int, np.ndarray]:
    """Per feature, measured − truth per run and axis (runs × 3, mm)."""
    return {
        i: np.array(points.get(i, []), float).reshape(-1, 3) - np.asarray(truth_w_mm[i])
        for i in ids
    }


def max_abs(values: list[np.ndarray] | dict[int, np.ndarray]) -> float:
    """The largest |value| over every array given (NaN when there is none)."""
    arrays = list(values.values()) if isinstance(values, dict) else list(values)
    flat = np.concatenate([np.ravel(a) for a in arrays]) if arrays else np.array([])
    flat = flat[~np.isnan(flat)]
    return float(np.max(np.abs(flat))) if flat.size else float("nan")


def paper_error_max(rows: dict[int, list[tuple[float, ...]]]) -> tuple[float, float]:
    """(per-axis, 3D) largest |measured − CMM| of a paper table 4/5 (mm)."""
    d = [np.array(rows[i]) - np.array(PAPER_CMM[i]) for i in rows]
    return max_abs(d), float(max(np.max(np.linalg.norm(e, axis=1)) for e in d))


def paper_sigma_max(table: dict[int, tuple[tuple[float, ...], ...]], column: int) -> float:
    """The largest σ of a paper table 2/3 for method column 0 (method 1) or 1 (method 2)."""
    return float(max(max(v[column]) for v in table.values()))


def world_without(text: str, sources: tuple[str, ...]) -> str:
    """The world file `text` with the error `sources` (keys of NOISE_SOURCES) switched off."""
    lines = text.split("\n")
    for src in sources:
        if src not in NOISE_SOURCES:
            raise ValueError(f"noise source {src!r}: not one of {', '.join(NOISE_SOURCES)}")
        for table, key, value in NOISE_SOURCES[src]:
            section, n = "", 0
            for i, line in enumerate(lines):
                if line.startswith("["):
                    section = line.strip()
                if re.match(rf"^{key} = ", line) and table in (None, section):
                    lines[i] = f"{key} = {value}"
                    n += 1
            if n == 0:
                where = f" in {table}" if table else ""
                raise ValueError(f"world file: no line '{key} = ...'{where} (noise source {src})")
    return "\n".join(lines)


def present_sources(text: str) -> tuple[str, ...]:
    """The NOISE_SOURCES the world file `text` has lines for (the ideal world lacks some)."""
    out = []
    for src in NOISE_SOURCES:
        try:
            world_without(text, (src,))
        except ValueError:
            continue
        out.append(src)
    return tuple(out)


def budget_worlds(sources: tuple[str, ...] = tuple(NOISE_SOURCES)) -> dict[str, tuple[str, ...]]:
    """Budget case -> sources switched off: all of them (`none` left on), then each in turn
    (`without_<source>`, every other source on)."""
    cases = {"none": sources}
    for src in sources:
        cases[f"without_{src}"] = (src,)
    return cases


def _cell(v: float) -> str:
    return "   n/a" if np.isnan(v) else f"{v:6.3f}"


def format_sigma_table(
    title: str,
    columns: list[tuple[str, dict[int, np.ndarray] | str]],
    ids: tuple[int, ...] = SIGMA_FEATURES,
) -> str:
    """Table 2/3 layout: one row per feature, per column σx σy σz (mm). A column is (label,
    table) or (label, why there is no table)."""
    width = 20
    lines = [title, "feature | " + " | ".join(f"{label:<{width}}" for label, _t in columns)]
    lines.append("        | " + " | ".join(f"{'σx     σy     σz':<{width}}" for _c in columns))
    for i in ids:
        cells = []
        for _label, table in columns:
            if isinstance(table, str):
                cells.append(f"{table[:width]:<{width}}")
            else:
                cells.append(" ".join(_cell(v) for v in table[i]))
        lines.append(f"{i:>7} | " + " | ".join(cells))
    return "\n".join(lines)


def paper_sigma_column(table: dict[int, tuple[tuple[float, ...], ...]], column: int) -> dict:
    """One method's column of a paper table 2/3 as arrays."""
    return {i: np.array(v[column]) for i, v in table.items()}


def format_cmm_table(
    title: str,
    ours: tuple[Points, dict[int, np.ndarray]] | str,
    paper: dict[int, list[tuple[float, ...]]] | None,
) -> str:
    """Table 4/5 layout: runs 1..5 and the CMM row, x y z per feature; ours (o1..o5, CMM =
    the truth), then the paper's (p1..p5, its CMM). `ours` may be why there is no table."""
    lines = [title, "run  " + " | ".join(f"{'feature ' + str(i):^32}" for i in CMM_FEATURES)]
    blocks: list[tuple[str, Any]] = [("o", ours)]
    if paper is not None:
        blocks.append(("p", (paper, PAPER_CMM)))
    for tag, block in blocks:
        if isinstance(block, str):
            lines.append(f"ours: {block}")
            continue
        rows, cmm = block
        for k in range(CMM_RUNS):
            cells = []
            for i in CMM_FEATURES:
                r = rows.get(i, [])
                cells.append(" ".join(f"{v:10.3f}" for v in r[k]) if k < len(r) else f"{'-':^32}")
            lines.append(f"{tag}{k + 1:<3} " + " | ".join(cells))
        cmm_cells = [" ".join(f"{v:10.3f}" for v in np.asarray(cmm[i])) for i in CMM_FEATURES]
        who = "truth" if tag == "o" else "paper"
        lines.append(f"{'CMM':<4} " + " | ".join(cmm_cells) + f"   ({who})")
    return "\n".join(lines)


# --- the runs ---------------------------------------------------------------------------------


def _collect(results: list[dict[str, Any]], key: str, into: Points, ids: tuple[int, ...]) -> None:
    """Append each result's `key` position of the features in `ids` to `into`."""
    for result in results:
        for f in result["features"]:
            if f["id"] in ids and f.get(key) is not None:
                into.setdefault(f["id"], []).append(np.array(f[key], float))


def _truth_fed_errors(result: dict[str, Any], truth: dict[int, dict[str, Any]]) -> list[float]:
    """`feature_errors` of the truth-fed positions."""
    fed = {
        "features": [{**f, "measured_w_mm": f.get("truth_fed_w_mm")} for f in result["features"]]
    }
    return list(feature_errors(fed, truth).values())


async def run_method(
    st: BenchStation, method: str, repeats: int, loads: int, cycle0: int
) -> dict[str, Any]:
    """Calibrate `method`, run tables 2-5 and the all-features pass; the raw tables."""
    robots = [r.name for r in st.config.robots]
    _record, cal_s = await st.calibrate(method, robots)
    t0 = time.perf_counter()
    clamped, truth = await st.measure_clamped(
        cycle0,
        repeats,
        feature_ids=list(TABLE_FEATURES),
        first_feature_ids=[f.id for f in st.features.features],
    )
    truth_w = {i: truth[i]["centre_w_mm"] for i in truth}
    full = clamped[0]
    not_measured = [f["id"] for f in full["features"] if f["measured_w_mm"] is None]
    t2, t2_floor, t3, t3_floor = {}, {}, {}, {}
    for key, t, fl in (("measured_w_mm", t2, t3), ("truth_fed_w_mm", t2_floor, t3_floor)):
        _collect(clamped, key, t, TABLE_FEATURES)
        _collect(clamped[:1], key, fl, TABLE_FEATURES)
    # the true centres per load: their σ is the fixture's relocation alone
    t3_truth: Points = {i: [truth_w[i]] for i in SIGMA_FEATURES}
    for k in range(1, loads):
        relocated, truth_k = await st.measure_clamped(cycle0 + k, 1, list(TABLE_FEATURES))
        _collect(relocated, "measured_w_mm", t3, TABLE_FEATURES)
        _collect(relocated, "truth_fed_w_mm", t3_floor, TABLE_FEATURES)
        for i in SIGMA_FEATURES:
            t3_truth[i].append(truth_k[i]["centre_w_mm"])
    cmm = {i: t2.get(i, [])[:CMM_RUNS] for i in CMM_FEATURES}
    cmm_floor = {i: t2_floor.get(i, [])[:CMM_RUNS] for i in CMM_FEATURES}
    return {
        "calibration_s": cal_s,
        "runs_s": time.perf_counter() - t0,
        "t2": sigma_table(t2, SIGMA_FEATURES),
        "t3": sigma_table(t3, SIGMA_FEATURES),
        "t2_floor": sigma_table(t2_floor, SIGMA_FEATURES),
        "t3_floor": sigma_table(t3_floor, SIGMA_FEATURES),
        "t3_truth": sigma_table(t3_truth, SIGMA_FEATURES),
        "t2_runs": {i: len(t2.get(i, [])) for i in SIGMA_FEATURES},
        "t3_runs": {i: len(t3.get(i, [])) for i in SIGMA_FEATURES},
        "cmm_points": cmm,
        "cmm_errors": axis_errors(cmm, truth_w, CMM_FEATURES),
        "cmm_floor_errors": axis_errors(cmm_floor, truth_w, CMM_FEATURES),
        "truth_w_mm": {i: truth_w[i] for i in CMM_FEATURES},
        "all_errors": list(feature_errors(full, truth).values()),
        "hole_errors": [
            e for i, e in feature_errors(full, truth).items() if st.features.by_id[i].kind == "hole"
        ],
        "surface_errors": [
            e for i, e in feature_errors(full, truth).items() if st.features.by_id[i].kind != "hole"
        ],
        "all_floor_errors": _truth_fed_errors(full, truth),
        "not_measured_all_pass": not_measured,
    }


async def run_budget(
    world_file: Path, method: str, suffix: str, case: str, off: tuple[str, ...]
) -> dict:
    """One calibration and one all-features pass in `world_file` with the `off` sources
    switched off; the full and the truth-fed (floor) error figures."""
    with tempfile.TemporaryDirectory(prefix="paper-budget-") as tmp:
        world = Path(tmp) / "world.toml"
        world.write_text(world_without(world_file.read_text(), off))  # noqa: ASYNC240 - small file, before the station starts
        async with BenchStation(time_scale=0.001, bodies=1, world=world) as st:
            st.record_captures()
            await st.calibrate(method, [r.name for r in st.config.robots])
            results, truth = await st.measure_clamped(1, 1)
    return budget_keys(
        suffix,
        case,
        (list(feature_errors(results[0], truth).values()), _truth_fed_errors(results[0], truth)),
    )


def budget_keys(
    suffix: str, case: str, errors: tuple[list[float], list[float]] | None
) -> dict[str, float | None]:
    """Budget figures from (full errors, truth-fed errors) of all features, or None each."""
    out: dict[str, float | None] = {}
    for tag, i in (("", 0), ("_floor", 1)):
        for stat, fn in (("max", np.max), ("median", np.median)):
            key = f"budget_{case}{tag}_error_{stat}_mm_{suffix}"
            out[key] = None if errors is None else float(fn(errors[i]))
    return out


def figures_of(suffix: str, raw: dict[str, Any] | None) -> dict[str, float | None]:
    """The JSON figures of one method (None everywhere when it has no runs)."""
    table = "t4" if suffix == "method1" else "t5"

    def cmm3d(r: dict[str, Any]) -> float:
        return max_abs([np.linalg.norm(e, axis=1) for e in r["cmm_errors"].values()])

    keys: dict[str, Any] = {
        f"t2_sigma_max_mm_{suffix}": lambda r: max_abs(r["t2"]),
        f"t3_sigma_max_mm_{suffix}": lambda r: max_abs(r["t3"]),
        f"{table}_error_max_mm_{suffix}": lambda r: max_abs(r["cmm_errors"]),
        f"{table}_error3d_max_mm_{suffix}": cmm3d,
        f"all_error_max_mm_{suffix}": lambda r: max(r["all_errors"]),
        f"all_error_median_mm_{suffix}": lambda r: np.median(r["all_errors"]),
        f"all_features_measured_{suffix}": lambda r: len(r["all_errors"]),
        f"hole_error_max_mm_{suffix}": lambda r: max(r["hole_errors"]),
        f"hole_error_median_mm_{suffix}": lambda r: np.median(r["hole_errors"]),
        f"surface_error_max_mm_{suffix}": lambda r: max(r["surface_errors"]),
        f"surface_error_median_mm_{suffix}": lambda r: np.median(r["surface_errors"]),
        f"floor_error_max_mm_{suffix}": lambda r: max(r["all_floor_errors"]),
        f"floor_error_median_mm_{suffix}": lambda r: np.median(r["all_floor_errors"]),
        f"floor_t2_sigma_max_mm_{suffix}": lambda r: max_abs(r["t2_floor"]),
        f"floor_t3_sigma_max_mm_{suffix}": lambda r: max_abs(r["t3_floor"]),
        f"fixture_t3_sigma_max_mm_{suffix}": lambda r: max_abs(r["t3_truth"]),
        f"floor_{table}_error_max_mm_{suffix}": lambda r: max_abs(r["cmm_floor_errors"]),
        f"calibration_s_{suffix}": lambda r: r["calibration_s"],
    }
    return {k: (None if raw is None else _figure(fn, raw)) for k, fn in keys.items()}


def _figure(fn: Any, raw: dict[str, Any]) -> float | None:
    """fn(raw) as a float; None (not measured) when its list is empty or it is NaN, e.g. a pass
    whose features all failed on a loaded machine."""
    try:
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # np.median of an empty list
            value = float(fn(raw))
    except ValueError:  # max() of an empty sequence
        return None
    return None if np.isnan(value) else value


def paper_figures() -> dict[str, float]:
    """The paper's own figures, computed from its tables the way ours are."""
    t4 = paper_error_max(PAPER_T4)
    t5 = paper_error_max(PAPER_T5)
    return {
        "paper_t2_sigma_max_mm_method1": paper_sigma_max(PAPER_T2, 0),
        "paper_t2_sigma_max_mm_method2": paper_sigma_max(PAPER_T2, 1),
        "paper_t3_sigma_max_mm_method1": paper_sigma_max(PAPER_T3, 0),
        "paper_t3_sigma_max_mm_method2": paper_sigma_max(PAPER_T3, 1),
        "paper_t4_error_max_mm_method1": t4[0],
        "paper_t4_error3d_max_mm_method1": t4[1],
        "paper_t5_error_max_mm_method2": t5[0],
        "paper_t5_error3d_max_mm_method2": t5[1],
    }


async def run(
    world: Path, repeats: int, loads: int, budget: tuple[str, ...], tables: bool = True
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Every method's tables (unless `tables` is off) and the budget of the methods (key
    suffixes) in `budget`; (figures, raw tables or why-not per key suffix)."""
    available = [m for m, _s, _l in METHOD_KEYS if m in METHODS]
    raws: dict[str, Any] = {s: NOT_AVAILABLE for m, s, _l in METHOD_KEYS if m not in METHODS}
    if not tables:
        raws |= {s: "tables not run (--budget-only)" for m, s, _l in METHOD_KEYS if m in METHODS}
        available = []
    vins = [vin(1)] * (loads * max(len(available), 1))
    async with BenchStation(time_scale=0.001, vins=vins, world=world) as st:
        st.record_captures()
        cycle = 1
        for method, suffix, _label in METHOD_KEYS:
            if method in available:
                try:
                    raws[suffix] = await run_method(st, method, repeats, loads, cycle)
                except CalibrationError as exc:
                    raws[suffix] = f"calibration failed: {exc}"
                cycle += loads
    figures: dict[str, Any] = {}
    for _m, suffix, _l in METHOD_KEYS:
        raw = raws[suffix]
        figures.update(figures_of(suffix, None if isinstance(raw, str) else raw))
    for method, suffix, _l in METHOD_KEYS:
        if suffix not in budget:
            continue
        for case, off in budget_worlds(present_sources(world.read_text())).items():  # noqa: ASYNC240 - small file, between runs
            result = None
            if method in METHODS:
                try:
                    result = await run_budget(world, method, suffix, case, off)
                except CalibrationError as exc:
                    raws[f"{suffix}_budget_{case}"] = f"calibration failed: {exc}"
                except DeviceError as exc:  # a loaded machine: the case is lost, not the run
                    raws[f"{suffix}_budget_{case}"] = f"device error: {exc}"
            figures.update(result or budget_keys(suffix, case, None))
    figures.update(paper_figures())
    return figures, raws


def print_tables(raws: dict[str, Any], repeats: int, loads: int) -> None:
    def column(suffix: str, key: str) -> dict[int, np.ndarray] | str:
        raw = raws[suffix]
        return raw if isinstance(raw, str) else raw[key]

    for name, key, paper in (
        (f"Table 2: σ of {repeats} measurements, body not relocated (mm)", "t2", PAPER_T2),
        (f"Table 3: σ over {loads} loads, body relocated each time (mm)", "t3", PAPER_T3),
    ):
        columns = [
            ("method 1 ours", column("method1", key)),
            ("method 1 paper", paper_sigma_column(paper, 0)),
            ("method 2 ours", column("method2", key)),
            ("method 2 paper", paper_sigma_column(paper, 1)),
            ("method 2c ours", column("method2c", key)),
            ("floor method 1", column("method1", f"{key}_floor")),
        ]
        print(format_sigma_table(name, columns))
        print()
    for title, suffix, paper in (
        ("Table 4: method 1, features 7, 62, 66 against the CMM (mm)", "method1", PAPER_T4),
        ("Table 5: method 2, features 7, 62, 66 against the CMM (mm)", "method2", PAPER_T5),
        ("Table 5c: method 2c, features 7, 62, 66 against the CMM (mm)", "method2c", None),
    ):
        raw = raws[suffix]
        ours = raw if isinstance(raw, str) else (raw["cmm_points"], raw["truth_w_mm"])
        print(format_cmm_table(title, ours, paper))
        print()
    labels = {s: lbl for _m, s, lbl in METHOD_KEYS}
    for s, raw in raws.items():
        if isinstance(raw, str):
            print(f"{labels.get(s, s)}: {raw}")
        elif raw["not_measured_all_pass"]:
            missing = raw["not_measured_all_pass"]
            print(f"{labels[s]}: not measured in the all-features pass: {missing}")


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return [None if np.isnan(x) else float(x) for x in np.ravel(v)]
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_jsonable(x) for x in v]
    if isinstance(v, float) and np.isnan(v):
        return None
    return v


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--repeats", type=int, default=15, help="table 2 measurements (default 15)")
    p.add_argument("--loads", type=int, default=15, help="table 3 loads (default 15)")
    p.add_argument(
        "--no-budget", action="store_true", help="skip the error-budget runs (error sources off)"
    )
    p.add_argument(
        "--budget-methods",
        nargs="+",
        default=[s for _m, s, _l in METHOD_KEYS],
        choices=[s for _m, s, _l in METHOD_KEYS],
        help="methods whose error budget is run (default all)",
    )
    p.add_argument(
        "--budget-only", action="store_true", help="only the error budget (no tables 2-5)"
    )
    p.add_argument(
        "--world", type=Path, default=ROOT / "config/sim/world.toml", help="world file (truth)"
    )
    args = p.parse_args()
    if args.repeats < CMM_RUNS or args.loads < 2:
        p.error(f"--repeats: at least {CMM_RUNS} (tables 4-5); --loads: at least 2")
    logging.basicConfig(level=logging.WARNING)
    logging.getLogger("can.interfaces.socketcand").setLevel(logging.ERROR)
    t0 = time.perf_counter()
    budget = () if args.no_budget else tuple(args.budget_methods)
    figures, raws = asyncio.run(
        run(args.world, args.repeats, args.loads, budget, not args.budget_only)
    )
    print_tables(raws, args.repeats, args.loads)
    report(
        "paper_tables (simulated station, real drivers)",
        figures,
        args.json,
        {
            "not_run": {s: r for s, r in raws.items() if isinstance(r, str)},
            "tables": _jsonable({s: r for s, r in raws.items() if not isinstance(r, str)}),
            "settings": {
                "repeats": args.repeats,
                "loads": args.loads,
                "budget": list(budget),
                "world": str(args.world),
            },
            "wall_s": time.perf_counter() - t0,
        },
    )


if __name__ == "__main__":
    main()
