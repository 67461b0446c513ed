"""Crash campaign: `kill -9` of stationd, station-sim and the Zenoh router at random moments.

`python -m bench.crash_campaign [--seed 16] [--daemon 20] [--sim 5] [--router 5] [--json PATH]`

A Stack (router, station-sim, stationd as processes, `station/tools/launch.py`) in a temporary
directory. Each round starts a cycle or a calibration of r1 (seeded choice), kills one process
(SIGKILL) after a seeded random delay within the run, restarts it and brings the station back
to idle (a PLC that faulted meanwhile, e.g. station heartbeat lost while busy, is cleared as
the line would, `sim/<id>/control` plc fault_code 0, then `reset`). Then it checks, reading the
SQLite stores directly:

- lost: a result committed before the kill that is missing after the restart;
- duplicated: a result id stored twice (the primary key forbids it) or delivered twice by the
  live `ResultFeed`; also counted: bodies with more than one stored result;
- partial calibrations: a stored calibration whose record lacks one of its robots;
- `PRAGMA integrity_check` of both stores (right after a daemon kill, before the restart);
- the next cycle: a verification `measure` after each round gets the number after the last
  one issued (a killed cycle's number is used up, never reused).

At the end every stored result must have reached the live feed. Slow (10-20 min); prints a
table and writes `--json`.
"""

from __future__ import annotations

import json
import random
import signal
import sqlite3
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

from bench.common import dump, machine, parser
from station.api.feed import ResultFeed
from station.tools.launch import Stack

RUN_S = {
    "cycle": 3.0,
    "calibration": 3.0,
}  # the kill falls uniformly within this (runs of r1 take ~3-5 s)
DEADLINE_S = 180.0


def _ro(path: Path) -> sqlite3.Connection:
    return sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=10.0)


class Campaign:
    def __init__(self, work: Path, seed: int) -> None:
        self.rng = random.Random(seed)
        # the daemon's plumbing, not accuracy: the per-unit sensor term off (every sensor its
        # nominal file), so that method 1 needs no sensor calibration first
        self.stack = Stack(work, time_scale=0.005, bodies=500, sensor_units=False)
        self.state_dir = work / "var" / "sim1"
        self.feed_ids: list[str] = []
        self.last_cycle = 0
        self.figures: Counter[str] = Counter()
        self.events: list[dict[str, Any]] = []

    # --- the stores, read directly ----------------------------------------------------------

    def result_ids(self) -> list[str]:
        with _ro(self.state_dir / "results.sqlite") as c:
            return [r[0] for r in c.execute("SELECT result_id FROM results")]

    def body_repeats(self) -> int:
        with _ro(self.state_dir / "results.sqlite") as c:
            rows = c.execute("SELECT body_id, COUNT(*) FROM results GROUP BY body_id")
            return sum(n - 1 for _, n in rows if n > 1)

    def integrity(self) -> bool:
        ok = True
        for name in ("results.sqlite", "calibrations.sqlite"):
            with _ro(self.state_dir / name) as c:
                ok &= c.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        return ok

    def partial_calibrations(self) -> int:
        with _ro(self.state_dir / "calibrations.sqlite") as c:
            rows = c.execute("SELECT robots, record FROM calibrations").fetchall()
            linked = c.execute(
                "SELECT calibration_id, COUNT(*) FROM calibration_robots GROUP BY calibration_id"
            ).fetchall()
        bad = 0
        for robots, record in rows:
            have = json.loads(record).get("robots", {})
            bad += any(r not in have for r in json.loads(robots))
        bad += sum(1 for _, n in linked if n == 0)
        return bad

    # --- the station --------------------------------------------------------------------------

    def status(self) -> dict[str, Any] | None:
        try:
            return self.stack.query("status", timeout=2.0)
        except Exception:  # the router is being restarted
            return None

    def wait(self, what: str, ready, timeout_s: float = DEADLINE_S) -> Any:
        deadline = time.monotonic() + timeout_s
        while not (value := ready()):
            if time.monotonic() > deadline:
                raise TimeoutError(f"{what} not within {timeout_s} s: {self.status()}")
            time.sleep(0.1)
        return value

    def control(self, request: dict[str, Any]) -> dict[str, Any]:
        (reply,) = self.stack.session.get(
            "sim/sim1/control", payload=json.dumps(request), timeout=10.0
        )
        return json.loads(reply.ok.payload.to_string())

    def back_to_idle(self) -> str:
        """Idle again after the restart; returns how (idle, reset, plc-cleared+reset)."""

        def settled() -> dict[str, Any] | None:
            s = self.status()
            return s if s and s["state"] in ("idle", "fault") else None

        s = self.wait("idle or fault", settled)
        if s["state"] == "idle":
            return "idle"
        if "latched at the line PLC" in s["reason"]:
            self.figures["plc_fault_reported_at_restart"] += 1
        how = "reset"
        if "line_plc" in s["reason"] and "device error" in s["reason"]:
            self.control({"device": "plc", "fault": "fault_code", "on": 0})
            how = "plc cleared + reset"

        def reset() -> bool:
            reply = self.stack.query("reset", timeout=2.0)
            return bool(reply and reply["ok"])

        self.wait("reset accepted", reset)
        return how

    def measure(self) -> int:
        """Start a cycle; its number."""

        def accepted() -> dict[str, Any] | None:
            reply = self.stack.query("measure", timeout=2.0)
            if reply and not reply["ok"] and "latched at the line PLC" in reply["error"]:
                self.figures["measure_refused_plc_fault"] += 1  # seen after the idle check
                self.back_to_idle()
                return None
            if reply and not reply["ok"] and "not connected" not in reply["error"]:
                raise RuntimeError(f"measure refused: {reply}")
            return reply if reply and reply["ok"] else None  # the PLC reconnects meanwhile

        return int(self.wait("measure accepted", accepted)["cycle"])

    def wait_idle(self) -> str:
        """Wait for the run to end; returns how the station got back to idle."""
        s = self.wait(
            "end of the run", lambda: (x := self.status()) and x["state"] in ("idle", "fault") and x
        )
        if s["state"] == "fault":
            self.figures["faults_after_restart"] += 1
            return f"fault ({s['reason']}): " + self.back_to_idle()
        return "idle"

    # --- one round ----------------------------------------------------------------------------

    def round(self, i: int, target: str) -> None:
        run = self.rng.choice(["cycle", "calibration"])
        delay = self.rng.uniform(0.0, RUN_S[run])
        if run == "cycle":
            self.last_cycle = self.measure()
        else:
            reply = self.stack.query("calibrate", {"method": "posture", "robots": ["r1"]})
            assert reply, "no reply to calibrate"
            assert reply["ok"], reply
        time.sleep(delay)  # the random moment of the crash
        before = set(self.result_ids())
        state = (self.status() or {}).get("state")
        self.stack.kill({"stationd": "stationd", "sim": "sim", "router": "router"}[target])
        if target == "stationd":
            self.figures["integrity_failures"] += not self.integrity()
            self.stack.start_daemon()
        elif target == "sim":
            self.stack.start_sim()
        else:
            self.stack.start_router()
        how = self.back_to_idle()
        self.wait_idle()
        after = self.result_ids()
        self.figures["lost"] += len(before - set(after))
        self.figures["duplicated_ids"] += len(after) - len(set(after))
        self.figures["partial_calibrations"] = self.partial_calibrations()
        self.figures["integrity_failures"] += not self.integrity()
        expected = self.last_cycle + 1
        got = self.measure()
        self.figures["misnumbered_cycles"] += got != expected
        self.last_cycle = got
        verified = self.wait_idle()
        self.figures[f"kills_{target}"] += 1
        self.events.append(
            {"round": i, "target": target, "run": run, "delay_s": round(delay, 2),
             "state_at_kill": state, "recovered_by": how, "next_cycle": got,
             "next_cycle_expected": expected, "next_cycle_ended": verified}
        )  # fmt: skip
        print(json.dumps(self.events[-1]), flush=True)

    def run(self, plan: list[str]) -> dict[str, Any]:
        self.stack.start()
        feed = ResultFeed(
            self.stack.session, self.stack.keys, lambda r: self.feed_ids.append(r["result_id"])
        )
        t0 = time.monotonic()
        try:  # a calibrated robot makes a cycle take its time (the others are not measured)
            assert self.stack.query("calibrate", {"method": "posture", "robots": ["r1"]})["ok"]
            self.wait_idle()
            for i, target in enumerate(plan):
                self.round(i, target)
            stored = set(self.result_ids())
            self.wait("every result at the feed", lambda: stored <= set(self.feed_ids), 60)
        finally:
            feed.close()
            self.stack.stop()
        counts = Counter(self.feed_ids)
        self.figures["feed_duplicates"] = sum(n - 1 for n in counts.values())
        self.figures["results_stored"] = len(stored)
        self.figures["results_not_at_feed"] = len(stored - set(self.feed_ids))
        self.figures["bodies_measured_twice"] = self.body_repeats()
        self.figures["duration_s"] = round(time.monotonic() - t0)
        return {"figures": dict(self.figures), "rounds": self.events, "machine": machine()}


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=16)
    p.add_argument("--daemon", type=int, default=20, help="kills of stationd")
    p.add_argument("--sim", type=int, default=5, help="kills of station-sim")
    p.add_argument("--router", type=int, default=5, help="kills of the Zenoh router")
    args = p.parse_args()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # the stack is stopped on the way
    plan = ["stationd"] * args.daemon + ["sim"] * args.sim + ["router"] * args.router
    random.Random(args.seed).shuffle(plan)
    with tempfile.TemporaryDirectory(prefix="crash-") as tmp:
        out = Campaign(Path(tmp), args.seed).run(plan)
    out["command"] = (
        f"python -m bench.crash_campaign --seed {args.seed} --daemon {args.daemon} "
        f"--sim {args.sim} --router {args.router}"
    )
    dump(out, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
