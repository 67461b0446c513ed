"""Fault matrix: every fault the sim can inject x phase (idle, mid-cycle, mid-calibration).

Faults (`sim/<id>/control`): tracker beam_broken, not_stable, not_warmed_up, meteo_invalid,
busy, silent, corrupt_checksum, repeat_count, garbage, unplugged; arm silent, corrupt_checksum,
lose_points, garbage, unplugged; camera (r1) fail, silent, corrupt_crc, drop_connection,
bad_header (magic, version, length); robot r1 can_silent, can_stale, can_bus_off, drive_fault,
modbus_silent, modbus_drop, modbus_exception (code 4), frozen (controller cycle), alarm,
offline; PLC fault_code, modbus_drop, modbus_silent, modbus_exception (code 6).

`python -m bench.fault_matrix [--hold 2] [--only tracker,plc] [--faults a,b] [--phases p,q]
[--json PATH]`; a `--faults` name may be qualified with its device (`plc.modbus_silent`).

A Stack (router, station-sim, stationd, `station/tools/launch.py`); r1 is calibrated first
(method 1, `posture`), so that a cycle measures r1's 17 features (the other robots are
NOT_MEASURED for want of a calibration). For each fault (`sim/<id>/control`) and phase:

1. start the phase (nothing; `measure`; `calibrate posture r1`) and, for a run, wait until it
   is under way (state measuring with r1's first feature reported / state calibrating);
2. inject the fault, hold it `--hold` s, watching `status` every 0.1 s: detected is the first
   change of the station state or of the health of the device concerned (its counters,
   connection or last error), with the time since the injection;
3. clear it, let the run end; record the end state and reason, for a cycle the r1 features
   NOT_MEASURED and the largest |deviation| of those measured (beside that of a clean cycle:
   a wrong number would stand out), for a calibration whether it was stored;
4. recover: a FAULT is reset (a PLC fault code is cleared first, as the line would); then a
   check cycle must measure all 17 features of r1.

Prints one JSON line per cell and a Markdown table (`--markdown PATH` writes it).
"""

from __future__ import annotations

import json
import re
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.common import machine, parser
from station.tools.launch import Stack

DEADLINE_S = 180.0
# (device, fault, on, off, health entries concerned); off None: a one-shot fault
FAULTS: list[tuple[str, str, Any, Any, tuple[str, ...]]] = [
    *[
        ("tracker", f, True, False, ("tracker",))
        for f in (
            "beam_broken",
            "not_stable",
            "not_warmed_up",
            "meteo_invalid",
            "busy",
            "silent",
            "corrupt_checksum",
            "repeat_count",
            "garbage",
            "unplugged",
        )
    ],
    ("arm", "silent", True, False, ("arm",)),
    ("arm", "corrupt_checksum", True, False, ("arm",)),
    ("arm", "lose_points", 3, 0, ("arm",)),
    ("arm", "garbage", True, False, ("arm",)),
    ("arm", "unplugged", True, False, ("arm",)),
    *[
        ("camera.r1", f, True, False, ("camera_r1",))
        for f in ("fail", "silent", "corrupt_crc", "drop_connection")
    ],
    *[
        ("camera.r1", "bad_header", v, False, ("camera_r1",))
        for v in ("magic", "version", "length")
    ],
    ("robot.r1", "can_silent", True, False, ("joints_r1",)),
    ("robot.r1", "can_stale", True, False, ("joints_r1",)),
    ("robot.r1", "can_bus_off", True, False, ("joints_r1",)),
    ("robot.r1", "drive_fault", 3, None, ("joints_r1", "motion_r1")),
    ("robot.r1", "modbus_silent", True, False, ("motion_r1",)),
    ("robot.r1", "modbus_drop", True, None, ("motion_r1",)),
    ("robot.r1", "modbus_exception", 4, 0, ("motion_r1",)),
    ("robot.r1", "frozen", True, False, ("motion_r1",)),
    ("robot.r1", "alarm", 17, None, ("motion_r1",)),
    ("robot.r1", "offline", True, False, ("motion_r1", "camera_r1")),
    ("plc", "fault_code", 30, 0, ("line_plc",)),
    ("plc", "modbus_drop", True, None, ("line_plc",)),
    ("plc", "modbus_silent", True, False, ("line_plc",)),
    ("plc", "modbus_exception", 6, 0, ("line_plc",)),
]
PHASES = ("idle", "mid-cycle", "mid-calibration")


class Matrix:
    def __init__(self, work: Path, hold_s: float) -> None:
        # the daemon's plumbing, not accuracy: the per-unit sensor term off (every sensor its
        # nominal file), so that method 1 needs no sensor calibration first
        self.stack = Stack(work, time_scale=0.005, bodies=500, sensor_units=False)
        self.hold_s = hold_s
        self.baseline_dev_mm = 0.0
        self._progress: list[dict[str, Any]] = []

    def status(self) -> dict[str, Any]:
        s = self.stack.query("status", timeout=5.0)
        assert s is not None, "no status"
        return s

    def wait(self, what: str, ready, timeout_s: float = DEADLINE_S) -> Any:
        deadline = time.monotonic() + timeout_s
        while not (value := ready()):
            if time.monotonic() > deadline:
                raise TimeoutError(f"{what} not within {timeout_s} s: {self.status()}")
            time.sleep(0.05)
        return value

    def control(self, device: str, fault: str, on: Any) -> None:
        request = {"device": device, "fault": fault, "on": on}
        (reply,) = self.stack.session.get(
            "sim/sim1/control", payload=json.dumps(request), timeout=15.0
        )
        answer = json.loads(reply.ok.payload.to_string())
        assert answer["ok"], answer

    def ended(self) -> dict[str, Any]:
        return self.wait(
            "end of the run", lambda: (s := self.status())["state"] in ("idle", "fault") and s
        )

    def r1_done(self, cycle: int) -> int:
        return sum(
            p.get("kind") == "feature" and p.get("cycle") == cycle and p["feature"]["robot"] == "r1"
            for p in list(self._progress)
        )

    def cycle_result(self, cycle: int) -> dict[str, Any] | None:
        for _, r in self.stack.history("results"):
            if r["cycle"] == cycle:
                return r
        return None

    def r1_figures(self, result: dict[str, Any] | None) -> dict[str, Any]:
        if result is None:
            return {"result": None}
        r1 = [f for f in result["features"] if f["robot"] == "r1"]
        measured = [f for f in r1 if f["status"] != "NOT_MEASURED"]
        devs = [max(abs(x) for x in f["deviation_w_mm"]) for f in measured if f["deviation_w_mm"]]
        reasons = sorted({f["reason"][:90] for f in r1 if f["status"] == "NOT_MEASURED"})
        return {
            "r1_not_measured": len(r1) - len(measured),
            "r1_max_dev_mm": round(max(devs), 3) if devs else None,
            "reasons": reasons[:2],
        }

    def measure_cycle(self) -> int:
        reply = self.wait(
            "measure accepted",
            lambda: (r := self.stack.query("measure", timeout=5.0)) and r["ok"] and r,
        )
        return int(reply["cycle"])

    def recover(self) -> str:
        s = self.status()
        if s["state"] != "fault":
            return "none needed"
        how = "reset"
        if "line_plc" in s["reason"] and "device error" in s["reason"]:
            self.control("plc", "fault_code", 0)
            how = "PLC fault cleared + reset"
        self.wait("reset", lambda: (r := self.stack.query("reset", timeout=5.0)) and r["ok"])
        return how

    def check_cycle(self) -> dict[str, Any]:
        cycle = self.measure_cycle()
        s = self.ended()
        figures = self.r1_figures(self.cycle_result(cycle))
        return {"state": s["state"], **figures}

    def cell(
        self, device: str, fault: str, on: Any, off: Any, names: tuple[str, ...], phase: str
    ) -> dict[str, Any]:
        cycle = None
        if phase == "mid-cycle":
            cycle = self.measure_cycle()
            self.wait("r1 under way", lambda: self.r1_done(cycle) >= 1)
        elif phase == "mid-calibration":
            reply = self.stack.query("calibrate", {"method": "posture", "robots": ["r1"]})
            assert reply, "no reply to calibrate"
            assert reply["ok"], reply
            self.wait("calibrating", lambda: self.status()["state"] == "calibrating")
        s0 = self.status()
        health0 = {n: s0["devices"].get(n) for n in names}
        t0 = time.monotonic()
        self.control(device, fault, on)
        detected, how = None, "not seen within the hold"
        while time.monotonic() - t0 < self.hold_s or (
            off is None and detected is None and time.monotonic() - t0 < 3 * self.hold_s
        ):
            s = self.status()
            changed = [
                n for n in names if _health_key(s["devices"].get(n)) != _health_key(health0[n])
            ]
            if detected is None and (s["state"] != s0["state"] or changed):
                detected = round(time.monotonic() - t0, 2)
                if s["state"] != s0["state"]:
                    how = f"state {s['state']}: {s['reason'][:80]}"
                else:
                    h = s["devices"][changed[0]]
                    error = str(h.get("last_error"))[:80]
                    how = f"{changed[0]} health: connected={h['connected']}, {error}"
            time.sleep(0.1)
        if off is not None:
            self.control(device, fault, off)
        end = self.ended() if phase != "idle" else self.status()
        out: dict[str, Any] = {
            "device": device,
            "fault": f"{fault}={on}" if isinstance(on, str) else fault,
            "phase": phase,
            "detected_s": detected,
            "detected_by": how,
            "end_state": end["state"],
            "end_reason": end["reason"][:120],
        }
        if cycle is not None:
            out.update(self.r1_figures(self.cycle_result(cycle)))
        if phase == "mid-calibration":
            out["calibration_stored"] = (
                re.match(r"calibration \d+ stored", end["reason"]) is not None
            )
        out["recovery"] = self.recover()
        check = self.check_cycle()
        out["recovered"] = check["state"] == "idle" and check.get("r1_not_measured") == 0
        if not out["recovered"]:
            out["check"] = check
            self.recover()
        return out

    def run(
        self, only: set[str] | None, faults: set[str] | None = None, phases: set[str] | None = None
    ) -> dict[str, Any]:
        self.stack.start()
        sub = self.stack.session.declare_subscriber(
            self.stack.keys.progress,
            lambda s: self._progress.append(json.loads(s.payload.to_string())),
        )
        cells = []
        try:
            assert self.stack.query("calibrate", {"method": "posture", "robots": ["r1"]})["ok"]
            first = self.ended()
            assert re.match(r"calibration \d+ stored", first["reason"]), first
            base = self.check_cycle()
            self.baseline_dev_mm = base.get("r1_max_dev_mm") or 0.0
            for device, fault, on, off, names in FAULTS:
                named = (
                    faults is None or fault in faults or f"{device.split('.')[0]}.{fault}" in faults
                )
                if (only and device.split(".")[0] not in only) or not named:
                    continue
                for phase in [p for p in PHASES if not phases or p in phases]:
                    try:
                        cell = self.cell(device, fault, on, off, names, phase)
                    except (TimeoutError, AssertionError) as exc:
                        cell = {
                            "device": device,
                            "fault": fault,
                            "phase": phase,
                            "error": str(exc)[:200],
                        }
                        self.recover()
                    cells.append(cell)
                    print(json.dumps(cell), flush=True)
        finally:
            sub.undeclare()
            self.stack.stop()
        return {"baseline": base, "cells": cells, "machine": machine()}


def _health_key(h: dict[str, Any] | None) -> Any:
    if h is None:
        return None
    return (
        h.get("connected"),
        h.get("last_error"),
        json.dumps(
            {k: v for k, v in h.items() if k.endswith("s") and isinstance(v, int)}, sort_keys=True
        ),
    )


def _cell(text: Any) -> str:
    return str(text).replace("|", "/")


def markdown(out: dict[str, Any]) -> str:
    head = ("device", "fault", "phase", "detected (s)", "detected by", "end state",
            "r1 not measured / max dev (mm)", "recovered (how)")  # fmt: skip
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in out["cells"]:
        first = [c["device"], c["fault"], c["phase"]]
        if "error" in c:
            rows.append(
                "| "
                + " | ".join([*first, "–", f"bench error: {c['error'][:80]}", "", "", ""])
                + " |"
            )
            continue
        figs = ""
        if "r1_not_measured" in c:
            figs = f"{c['r1_not_measured']} / {c['r1_max_dev_mm']}"
        elif "calibration_stored" in c:
            figs = "calibration stored" if c["calibration_stored"] else "nothing stored"
        detected = "not seen" if c["detected_s"] is None else c["detected_s"]
        cells = [
            *first,
            detected,
            c["detected_by"],
            f"{c['end_state']}: {c['end_reason'][:60]}",
            figs,
            f"{'yes' if c['recovered'] else 'NO'} ({c['recovery']})",
        ]
        rows.append("| " + " | ".join(_cell(x) for x in cells) + " |")
    return "\n".join(rows) + "\n"


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--hold", type=float, default=2.0, help="seconds a fault is held")
    p.add_argument("--only", default="", help="device kinds, e.g. tracker,plc")
    p.add_argument("--faults", default="", help="fault names, e.g. modbus_silent,alarm")
    p.add_argument("--phases", default="", help=f"a subset of {','.join(PHASES)}")
    p.add_argument("--markdown", type=Path, help="write the table here")
    p.add_argument("--work", type=Path, help="run in this directory and keep it (logs)")
    args = p.parse_args()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # the stack is stopped on the way
    only, faults, phases = (
        set(a.split(",")) if a else None for a in (args.only, args.faults, args.phases)
    )
    if args.work:  # kept: the processes' logs stay there
        args.work.mkdir(parents=True, exist_ok=True)
        out = Matrix(args.work, args.hold).run(only, faults, phases)
    else:
        with tempfile.TemporaryDirectory(prefix="faults-") as tmp:
            out = Matrix(Path(tmp), args.hold).run(only, faults, phases)
    table = markdown(out)
    print(table)
    if args.markdown:
        args.markdown.write_text(table)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
