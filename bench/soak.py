"""Soak: many cycles back to back; the daemon's memory, file descriptors and threads, and every
result stored and published exactly once.

`python -m bench.soak [--cycles 1000] [--warmup 100] [--time-scale 0.002] [--calibrate]
[--sample 10] [--max-s S] [--json PATH]`

A Stack (router, station-sim, stationd as processes, `station/tools/launch.py`). With
`--calibrate` r1 is calibrated first (method 1), so that each cycle measures its 17 features
(vision included, about 5 s a cycle on this machine); without it every feature is
NOT_MEASURED for want of a calibration and a cycle is the PLC handshake, the store, the outbox
and the publications only. Every `--sample` cycles it reads the daemon's `/proc/<pid>/status`
(VmRSS, Threads) and counts `/proc/<pid>/fd`. A `ResultFeed` subscribes throughout. Figures:
RSS after the warm-up and at the end (growth in %), fds and threads min/max after the warm-up,
results stored (SQLite), distinct result ids at the feed, ids delivered twice, ids stored but
never delivered. `--max-s` ends the soak early (after the cycle running then) when the wall
time is spent; `cycles` reports how many ran.
"""

from __future__ import annotations

import re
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

DEADLINE_S = 300.0  # one cycle, on a loaded machine


def proc_figures(pid: int) -> dict[str, int]:
    """RSS (kB), threads and open fds of process `pid`, from /proc."""
    status = Path(f"/proc/{pid}/status").read_text()
    rss = int(re.search(r"^VmRSS:\s+(\d+) kB", status, re.M).group(1))  # type: ignore[union-attr]
    threads = int(re.search(r"^Threads:\s+(\d+)", status, re.M).group(1))  # type: ignore[union-attr]
    fds = len(list(Path(f"/proc/{pid}/fd").iterdir()))
    return {"rss_kb": rss, "threads": threads, "fds": fds}


class Soak:
    def __init__(self, work: Path, time_scale: float, cycles: int) -> None:
        self.stack = Stack(work, time_scale=time_scale, bodies=cycles + 10)
        self.results_db = work / "var" / "sim1" / "results.sqlite"
        self.feed_ids: list[str] = []

    def status(self) -> dict[str, Any]:
        s = self.stack.query("status", timeout=5.0)
        assert s is not None, "no status"
        return s

    def until_idle(self) -> dict[str, Any]:
        deadline = time.monotonic() + DEADLINE_S
        while (s := self.status())["state"] not in ("idle", "fault"):
            if time.monotonic() > deadline:
                raise TimeoutError(f"run not ended within {DEADLINE_S} s: {s}")
            time.sleep(0.05)
        return s

    def stored(self) -> int:
        with sqlite3.connect(f"file:{self.results_db}?mode=ro", uri=True, timeout=10.0) as c:
            return int(c.execute("SELECT COUNT(*) FROM results").fetchone()[0])

    def run(
        self, cycles: int, warmup: int, sample: int, calibrate: bool, max_s: float
    ) -> dict[str, Any]:
        samples: list[dict[str, Any]] = []
        faults: list[str] = []
        t0 = time.monotonic()
        feed: ResultFeed | None = None
        try:
            self.stack.start()
            feed = ResultFeed(
                self.stack.session,
                self.stack.keys,
                lambda r: self.feed_ids.append(r["result_id"]),
            )
            if calibrate:
                assert self.stack.query("calibrate", {"method": "posture", "robots": ["r1"]})["ok"]
                s = self.until_idle()
                assert re.match(r"calibration \d+ stored", s["reason"]), s
            pid = self.stack.procs["stationd"].pid
            done = 0
            for i in range(1, cycles + 1):
                if time.monotonic() - t0 > max_s and i > warmup + sample:
                    break
                reply = self.stack.query("measure", timeout=5.0)
                assert reply, "no reply to measure"
                assert reply["ok"], reply
                s = self.until_idle()
                if s["state"] == "fault":  # counted, reset, and the soak goes on
                    faults.append(s["reason"][:160])
                    reset = self.stack.query("reset", timeout=5.0)
                    assert reset, "no reply to reset"
                    assert reset["ok"], reset
                done = i
                if i % sample == 0 or i == warmup:
                    samples.append({"cycle": i, **proc_figures(pid)})
            if samples[-1]["cycle"] != done:
                samples.append({"cycle": done, **proc_figures(pid)})
            stored = self.stored()
            deadline = time.monotonic() + 60
            while len(set(self.feed_ids)) < stored and time.monotonic() < deadline:
                time.sleep(0.2)
        finally:
            if feed is not None:
                feed.close()
            self.stack.stop()
        after = [x for x in samples if x["cycle"] >= warmup]
        counts = Counter(self.feed_ids)
        rss0, rss1 = after[0]["rss_kb"], after[-1]["rss_kb"]
        return {
            "figures": {
                "cycles": done,
                "calibrated_r1": calibrate,
                "duration_s": round(time.monotonic() - t0),
                "rss_after_warmup_kb": rss0,
                "rss_end_kb": rss1,
                "rss_growth_pct": round(100.0 * (rss1 - rss0) / rss0, 2),
                "fds_min_max": [min(x["fds"] for x in after), max(x["fds"] for x in after)],
                "threads_min_max": [
                    min(x["threads"] for x in after),
                    max(x["threads"] for x in after),
                ],
                "results_stored": stored,
                "results_at_feed": len(counts),
                "results_delivered_twice": sum(n > 1 for n in counts.values()),
                "results_never_delivered": stored - len(counts),
                "faults": len(faults),
            },
            "faults": faults,
            "samples": samples,
            "machine": machine(),
        }


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--cycles", type=int, default=1000)
    p.add_argument("--warmup", type=int, default=100, help="cycles before the RSS reference")
    p.add_argument("--time-scale", type=float, default=0.002, help="sim time scale")
    p.add_argument("--sample", type=int, default=10, help="read /proc every this many cycles")
    p.add_argument("--calibrate", action="store_true", help="calibrate r1 first (vision runs)")
    p.add_argument("--max-s", type=float, default=float("inf"), help="wall time budget (s)")
    args = p.parse_args()
    if not 0 < args.warmup <= args.cycles:
        p.error("--warmup: must be in 1..--cycles")
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # the stack is stopped on the way
    with tempfile.TemporaryDirectory(prefix="soak-") as tmp:
        out = Soak(Path(tmp), args.time_scale, args.cycles).run(
            args.cycles, args.warmup, args.sample, args.calibrate, args.max_s
        )
    out["command"] = (
        f"python -m bench.soak --cycles {args.cycles} --warmup {args.warmup} "
        f"--time-scale {args.time_scale} --sample {args.sample}"
        + (" --calibrate" if args.calibrate else "")
        + (f" --max-s {args.max_s:g}" if args.max_s != float("inf") else "")
    )
    dump(out, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
