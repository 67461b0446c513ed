"""Gauge studies through the command on the simulated station, beside the paper's tables 2/3.

Run: .venv/bin/python -m bench.bench_study [--runs 25] [--robots r1] [--method posture]
     [--time-scale 0.001] [--json PATH]

The whole station as separate processes (`station.tools.launch.Stack`: router, station-sim
with `--same-body` and `--plc-watchdog`, stationd) on the realistic world
`config/sim/world.toml` with its per-unit sensors switched off (`[sensor_units] enabled =
false`: every sensor is its nominal file, so a global calibration needs no sensor calibration
first; every other truth term of the world stays on). `--robots` are calibrated by
`cmd/calibrate` with `--method` (the other robots stay uncalibrated: their features are not
measured, and the study names them unmeasured), then `stationctl study repeatability --runs N
--json` (table 2: clamped once, measured N times) and `stationctl study reproducibility --runs
N --json` (table 3: re-clamped every run) run as an operator would, each until the station is
idle again. Keys per kind k:

- `k_sigma_max_mm` / `k_sigma_median_mm`: over the characteristics measured in every run
  (x, y, z of holes, the normal of surface points; σ ddof 1), `k_sigma_xyz_max_mm` the study's
  own largest σ of x, y, z (what the paper's tables state: 0.07 / 0.13 mm);
- `k_cg_min` / `k_cg_median`, `k_cgk_min` / `k_cgk_median`, `k_pct_grr_max` /
  `k_pct_grr_median` (type-1 study with each feature's tolerance, `station.quality.gauge`;
  a key is left out where no characteristic has the figure: Cgk needs a reference value);
- `k_characteristics` (measured in every run), `k_unmeasured`; `k_wall_s`;
- `repeatability_RP_mm`: the ISO 9283 pose repeatability RP of the point scatter the
  repeatability study saw at the holes, 3.62 · √(mean σ² over their x, y, z) (RP = l̄ + 3 s_l =
  3.62 σ for an isotropic normal scatter, `station.quality.feature_uncertainty.RP_PER_SIGMA`):
  robot, sensor noise and whatever drifts over the runs, so an upper bound of the robot's own
  RP at the feature points (what `[robot] repeatability_mm` states for the U95).
The study records themselves (without the runs) are in the JSON's `studies`, and each is
written to PATH with the suffix `.repeatability.json` / `.reproducibility.json` as soon as
its study ends.
"""

from __future__ import annotations

import json
import math
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.common import parser, report
from station.quality.feature_uncertainty import RP_PER_SIGMA
from station.tools.launch import Stack

CALIBRATION_TIMEOUT_S = 3600.0  # a loaded machine
PAPER_SIGMA_MM = {"repeatability": 0.07, "reproducibility": 0.13}


def calibrate(stack: Stack, method: str, robots: list[str]) -> str:
    reply = stack.query("calibrate", {"method": method, "robots": robots}, timeout=10.0)
    if not reply or not reply.get("ok"):
        raise RuntimeError(f"calibrate refused: {reply}")
    deadline, started = time.monotonic() + CALIBRATION_TIMEOUT_S, False
    while time.monotonic() < deadline:
        s = stack.query("status", timeout=5.0)
        if s is None:
            continue
        if s["state"] not in ("idle", "fault"):
            started = True
        elif re.fullmatch(r"calibration \d+ stored", s["reason"]):
            return str(s["reason"])
        elif started or s["state"] == "fault":
            raise RuntimeError(f"calibration failed: {s['state']}: {s['reason']}")
        time.sleep(0.5)
    raise TimeoutError(f"calibration not done within {CALIBRATION_TIMEOUT_S} s")


def study(stack: Stack, kind: str, runs: int) -> dict[str, Any]:
    argv = [sys.executable, "-m", "station.cli.stationctl", "study", kind, "--runs", str(runs)]
    argv += ["--json", "--connect", stack.endpoint, "--station", stack.keys.station_id]
    done = subprocess.run(argv, env=stack.env, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"stationctl study {kind}: rc {done.returncode}: {done.stderr[-2000:]}")
    return dict(json.loads(done.stdout))


def rp_of_holes(record: dict[str, Any]) -> float:
    """ISO 9283 RP (mm) of the scatter at the holes: 3.62 · √(mean σ² over x, y, z)."""
    sigma = [
        float(r["sigma_mm"])
        for r in record["rows"]
        if r["error"] is None and r["characteristic"].rsplit(".", 1)[-1] in ("X", "Y", "Z")
    ]
    if not sigma:
        raise RuntimeError("no hole's x, y, z measured in every run")
    return RP_PER_SIGMA * math.sqrt(statistics.fmean(s * s for s in sigma))


def figures(kind: str, record: dict[str, Any], wall_s: float) -> dict[str, float]:
    rows = [r for r in record["rows"] if r["error"] is None]
    if not rows:
        raise RuntimeError(f"{kind}: no characteristic measured in every run")

    def vals(key: str) -> list[float]:
        return [float(r[key]) for r in rows if r[key] is not None]

    out = {
        f"{kind}_sigma_xyz_max_mm": float(record["max_sigma_mm"]),
        f"{kind}_paper_sigma_mm": PAPER_SIGMA_MM[kind],
    }
    for key, name in (("sigma_mm", "sigma"), ("cg", "cg"), ("cgk", "cgk"), ("pct_grr", "pct_grr")):
        v = vals(key)  # Cgk and %GRR are null where the study cannot state them
        if v:
            unit = "_mm" if key == "sigma_mm" else ""
            worst = max(v) if key in ("sigma_mm", "pct_grr") else min(v)
            edge = "max" if key in ("sigma_mm", "pct_grr") else "min"
            out[f"{kind}_{name}_{edge}{unit}"] = worst
            out[f"{kind}_{name}_median{unit}"] = statistics.median(v)
    return out | {
        f"{kind}_characteristics": float(len(rows)),
        f"{kind}_unmeasured": float(len(record["rows"]) - len(rows)),
        f"{kind}_wall_s": wall_s,
    }


def main() -> None:
    p = parser(__doc__.split("\n")[0])
    p.add_argument("--runs", type=int, default=25, help="runs per study (25)")
    p.add_argument("--robots", default="r1", help="robots to calibrate, comma-separated (r1)")
    p.add_argument("--method", default="posture", help="their calibration method (posture)")
    p.add_argument("--time-scale", type=float, default=0.001, help="sim time scale (0.001)")
    p.add_argument(
        "--plc-watchdog",
        type=float,
        default=30.0,
        help="station-sim's PLC heartbeat watchdog, s (30: a shared machine's load can hold "
        "stationd's loop past the PLC's usual 1 s)",
    )
    args = p.parse_args()
    robots = args.robots.split(",")
    out: dict[str, float] = {}
    records: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="bench-study-") as tmp:
        stack = Stack(
            Path(tmp),
            time_scale=args.time_scale,
            bodies=args.runs + 5,
            sim_args=("--same-body", "--plc-watchdog", str(args.plc_watchdog)),
            sensor_units=False,
        )
        try:
            stack.start()
            t0 = time.monotonic()
            calibrated = calibrate(stack, args.method, robots)
            out["calibration_wall_s"] = time.monotonic() - t0
            print(calibrated, file=sys.stderr)
            for kind in ("repeatability", "reproducibility"):
                t0 = time.monotonic()
                record = records[kind] = study(stack, kind, args.runs)
                if args.json is not None:  # the record first: nothing lost if a figure fails
                    args.json.parent.mkdir(parents=True, exist_ok=True)
                    args.json.with_suffix(f".{kind}.json").write_text(json.dumps(record, indent=1))
                out.update(figures(kind, record, time.monotonic() - t0))
                if kind == "repeatability":
                    out["repeatability_RP_mm"] = rp_of_holes(record)
                print(f"{kind}: largest σ {record['max_sigma_mm']} mm", file=sys.stderr)
        finally:
            stack.stop()
    settings = {
        "runs": args.runs,
        "robots": robots,
        "method": args.method,
        "time_scale": args.time_scale,
        "plc_watchdog_s": args.plc_watchdog,
        "world": "config/sim/world.toml, [sensor_units] enabled = false",
    }
    report("gauge studies through stationctl", out, args.json, {**settings, "studies": records})


if __name__ == "__main__":
    main()
