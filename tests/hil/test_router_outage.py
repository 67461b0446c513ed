"""The Zenoh router killed and restarted during cycles: every result reaches a live subscriber
once by result id (`station.api.feed.ResultFeed`), and `stationctl measure` returns it."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from station.api.feed import ResultFeed
from station.tools.launch import Stack

DEADLINE_S = 120.0  # the one scaled constant: generous for a loaded 2-core machine
OUTAGE_S = 3.0
# the router is killed once r1 has done this many of its 17 features: early in the cycle, and
# near its end, so that the result is committed (and put) while the router is down
KILL_AFTER = (3, 16, 10, 16, 17)


@pytest.fixture
def stack(tmp_path):
    # plumbing, not accuracy: the per-unit sensor term switched off (every sensor its nominal
    # file), so that method 1 on r1 needs no sensor calibration first (with its own unit r1's
    # nominal-file surface points 6 and 31 find no L2 stripe: NOT_MEASURED)
    s = Stack(tmp_path, time_scale=0.005, bodies=20, sensor_units=False)
    s.start()
    yield s
    s.stop()


def wait_until(what: str, ready, timeout_s: float = DEADLINE_S):
    deadline = time.monotonic() + timeout_s
    while not (value := ready()):
        assert time.monotonic() < deadline, f"{what} not within {timeout_s} s"
        time.sleep(0.05)
    return value


def state(stack: Stack) -> str | None:
    status = stack.query("status", timeout=2.0)
    return None if status is None else status["state"]


def measure_through_router_outages(stack: Stack, outages: int) -> None:
    assert stack.query("calibrate", {"method": "posture", "robots": ["r1"]})["ok"]
    stack.wait_state("idle", DEADLINE_S)  # a calibrated robot makes the cycle take its time
    got: list[str] = []
    feed = ResultFeed(stack.session, stack.keys, lambda r: got.append(r["result_id"]))
    done: dict[int, int] = {}  # cycle -> r1 features reported

    def on_progress(sample) -> None:
        p = json.loads(sample.payload.to_string())
        if p.get("kind") == "feature" and p["feature"]["robot"] == "r1":
            done[p["cycle"]] = done.get(p["cycle"], 0) + 1

    sub = stack.session.declare_subscriber(stack.keys.progress, on_progress)
    returned = []
    try:
        for i in range(outages):
            ctl = subprocess.Popen(
                [sys.executable, "-m", "station.cli.stationctl", "measure", "--connect",
                 stack.endpoint, "--station", "sim1", "--json", "--timeout", str(DEADLINE_S)],
                env=stack.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            )  # fmt: skip
            wait_until("measuring", lambda: state(stack) == "measuring")
            cycle = stack.query("status")["cycle"]
            n = KILL_AFTER[i]
            wait_until("r1 under way", lambda c=cycle, n=n: done.get(c, 0) >= n)
            stack.kill("router")
            time.sleep(OUTAGE_S)  # the outage itself (not a synchronisation)
            stack.start_router()
            out, err = ctl.communicate(timeout=DEADLINE_S + 30)
            assert ctl.returncode == 0, err
            returned.append(json.loads(out)["result_id"])
            wait_until("idle after the cycle", lambda: state(stack) == "idle")
        stored = {r["result_id"] for _, r in stack.history("results")}
        assert len(stored) == outages
        assert set(returned) == stored
        wait_until("every result at the live subscriber", lambda: set(got) == stored)
        assert sorted(got) == sorted(stored)  # each once
    finally:
        sub.undeclare()
        feed.close()


def test_two_router_outages_mid_cycle_lose_no_result(stack):
    measure_through_router_outages(stack, 2)


@pytest.mark.slow
def test_five_router_outages_mid_cycle_lose_no_result(stack):
    measure_through_router_outages(stack, 5)
