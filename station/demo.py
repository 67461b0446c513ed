"""`make demo`: the simulated station, end to end, as an operator would run it.

Starts a Zenoh router (a Python session in router mode), `station-sim` (the simulated cell and
its sim operator) and `stationd` with the default station config, each as its own process on
127.0.0.1; then, through `stationctl` only: status, calibration — each robot's sensor (camera
and laser planes), then method 1 for r1 and r2, method 2c (identified kinematic model) for r3
and r4, as config/station.toml assigns them; the sim operator answers the prompts — the
measurement of three bodies, the results table, exports, a report per body (`stationctl
report`), one feature's SPC (`stationctl spc`) and the status.
Writes `var/demo/report.md` (plus `results.csv`, `results.dfq` and per body an HTML report and
a PNG deviation map in `var/demo/reports/`) and stops every process it started. `var/demo` is
the demo's scratch folder and is made anew each run.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from typing import Any

from station.api.codec import parse_payload
from station.api.models import CalibrationHistoryEntry, CycleResult
from station.tools.launch import ROOT, Stack

WORK = ROOT / "var" / "demo"


def stationctl(stack: Stack, *args: str, capture: bool = False) -> str:
    """Run `stationctl` against the demo's router; its output goes to the terminal."""
    cmd = [
        sys.executable,
        "-m",
        "station.cli.stationctl",
        *args[:1],
        "--connect",
        stack.endpoint,
        *args[1:],
    ]
    print(f"\n$ stationctl {' '.join(args)}", flush=True)
    proc = subprocess.run(
        cmd, env=stack.env, text=True, check=False, stdout=subprocess.PIPE if capture else None
    )
    if proc.returncode != 0:
        raise SystemExit(f"stationctl {args[0]} failed (exit {proc.returncode})")
    return proc.stdout or ""


def report(
    results: list[dict[str, Any]], calibrations: list[dict[str, Any]], seconds: dict[str, float]
) -> str:
    """The demo report (Markdown)."""
    lines = [
        "# Simulated station demo report",
        "",
        f"Generated {time.strftime('%Y-%m-%d %H:%M:%S')} by `make demo`.",
        "",
        "## Calibrations",
        "",
        "| robot | method | calibration id | version | created |",
        "|---|---|---|---|---|",
    ]
    for cal in sorted(calibrations, key=lambda c: c["robot"]):
        lines.append(
            f"| {cal['robot']} | {cal['method']} | {cal['id']} | "
            f"{cal['versions'][cal['robot']]} | {cal['created_utc']} |"
        )
    lines += [
        "",
        "## Bodies",
        "",
        "| body | verdict | OK | NOK | not measured | max \\|deviation\\| mm |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        counts = {
            s: sum(f["status"] == s for f in r["features"]) for s in ("OK", "NOK", "NOT_MEASURED")
        }
        devs = [
            max(abs(d) for d in f["deviation_w_mm"])
            for f in r["features"]
            if f["deviation_w_mm"] is not None and f["kind"] == "hole"
        ]
        lines.append(
            f"| {r['body_id']} | {r['verdict']} | {counts['OK']} | {counts['NOK']} | "
            f"{counts['NOT_MEASURED']} | {max(devs):.3f} |"
        )
    lines += ["", "## Timing (wall clock, simulated motion at the demo's time scale)", ""]
    lines += [f"- {k}: {v:.1f} s" for k, v in seconds.items()]
    lines += [
        "",
        "Deviations are measured minus CAD nominal in the body frame W. The simulated "
        "body type deviates from CAD by about 0.25 mm per axis (config/sim/world.toml), so "
        "NOK features are the body's, not the station's.",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m station.demo", description=__doc__)
    parser.add_argument(
        "--time-scale",
        type=float,
        default=0.02,
        help="simulated motion and instrument times × this (default 0.02)",
    )
    parser.add_argument("--bodies", type=int, default=3)
    args = parser.parse_args()
    if WORK.exists():
        shutil.rmtree(WORK)
    WORK.mkdir(parents=True)
    stack = Stack(WORK, time_scale=args.time_scale, bodies=args.bodies)
    seconds: dict[str, float] = {}
    print("Starting the Zenoh router, station-sim and stationd (logs in var/demo/*.log) ...")
    t0 = time.monotonic()
    try:
        stack.start()
        seconds["start"] = time.monotonic() - t0
        stationctl(stack, "status")
        t = time.monotonic()
        calibrate = ("calibrate", "--watch", "--timeout", "1200", "--method")
        # Each sensor is its own unit (config/sim/world.toml): calibrated first, so that the
        # global calibrations and the vision measure with its camera and laser planes (with the
        # nominal file r4's target spheres miss method 2c's 0.08 mm check and the L2 stripe of
        # several surface points is not found).
        stationctl(stack, *calibrate, "sensor", "--robots", "r1,r2,r3,r4")
        seconds["calibration, sensor (camera and laser planes), r1-r4"] = time.monotonic() - t
        t = time.monotonic()
        stationctl(stack, *calibrate, "posture", "--robots", "r1,r2")
        seconds["calibration, method 1 (per posture), r1 and r2"] = time.monotonic() - t
        t = time.monotonic()
        stationctl(stack, *calibrate, "kinematic_compensated", "--robots", "r3,r4")
        seconds["calibration, method 2c (compensated model), r3 and r4"] = time.monotonic() - t
        results = []
        for i in range(args.bodies):
            t = time.monotonic()
            out = stationctl(stack, "measure", "--json", "--timeout", "600", capture=True)
            results.append(parse_payload(CycleResult, json.loads(out)).model_dump())
            seconds[f"body {i + 1} ({results[-1]['body_id']})"] = time.monotonic() - t
            stationctl(
                stack, "results", "--body-id", results[-1]["body_id"], "--limit", "1", "--details"
            )
        stationctl(stack, "results", "--limit", str(args.bodies))
        stationctl(stack, "export", "--format", "csv", "--out", str(WORK / "results.csv"))
        stationctl(stack, "export", "--format", "dfq", "--out", str(WORK / "results.dfq"))
        calibrations = [
            parse_payload(CalibrationHistoryEntry, payload).model_dump()
            for _, payload in stack.history("calibration")
        ]
        (WORK / "report.md").write_text(report(results, calibrations, seconds))
        print(f"\nReport: {WORK / 'report.md'} (exports: results.csv, results.dfq)")
        for r in results:
            stationctl(stack, "report", "--body-id", r["body_id"], "--out", str(WORK / "reports"))
        stationctl(stack, "spc", "--feature", results[0]["features"][0]["name"])
        stationctl(stack, "status")
    finally:
        stack.stop()
    print(f"All processes stopped; the demo took {time.monotonic() - t0:.0f} s.")


if __name__ == "__main__":
    main()
