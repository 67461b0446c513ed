"""A short outage mid-cycle is ridden out: over Zenoh, router + station-sim + stationd."""

from __future__ import annotations

import json
import re
import time

import pytest

from station.tools.launch import Stack

DEADLINE_S = 120.0  # the one scaled constant: generous for a loaded 2-core machine


@pytest.fixture
def stack(tmp_path):
    # plumbing, not accuracy: the per-unit sensor term switched off (every sensor its nominal
    # file), so that method 1 on r1 needs no sensor calibration first (with its own unit r1's
    # nominal-file surface points 6 and 31 find no L2 stripe: NOT_MEASURED)
    s = Stack(tmp_path, time_scale=0.005, bodies=3, sensor_units=False)
    s.start()
    yield s
    s.stop()


def control(stack: Stack, request: dict) -> dict:
    (reply,) = stack.session.get("sim/sim1/control", payload=json.dumps(request), timeout=15.0)
    return json.loads(reply.ok.payload.to_string())


def wait_until(what: str, ready, timeout_s: float = DEADLINE_S):
    deadline = time.monotonic() + timeout_s
    while True:
        value = ready()
        if value:
            return value
        assert time.monotonic() < deadline, f"{what} not within {timeout_s} s"
        time.sleep(0.05)


def test_a_robot_offline_for_3_s_mid_cycle_costs_a_delay_not_its_features(stack):
    assert stack.query("calibrate", {"method": "posture", "robots": ["r1"]})["ok"]
    stack.wait_state("idle", DEADLINE_S)
    progress: list[dict] = []
    sub = stack.session.declare_subscriber(
        stack.keys.progress, lambda s: progress.append(json.loads(s.payload.to_string()))
    )
    assert stack.query("measure")["ok"]

    def r1_done() -> int:
        return sum(p.get("feature", {}).get("robot") == "r1" for p in list(progress))

    wait_until("r1 under way", lambda: r1_done() >= 1)
    assert control(stack, {"device": "robot.r1", "fault": "offline", "on": True})["ok"]
    before = r1_done()

    def r1_links() -> dict[str, bool]:
        devices = stack.query("status")["devices"]
        return {n: h["connected"] for n, h in devices.items() if n.endswith("r1")}

    wait_until("the daemon sees r1's links go", lambda: not all(r1_links().values()))
    time.sleep(3.0)  # the outage itself (not a synchronisation)
    status = stack.query("status")
    assert status["state"] == "measuring", (before, status)
    assert r1_done() < 17, "r1 was done before its outage: the test proves nothing"
    assert control(stack, {"device": "robot.r1", "fault": "offline", "on": False})["ok"]
    status = stack.wait_state("idle", DEADLINE_S)
    assert "done" in status["reason"], status
    sub.undeclare()
    ((_, result),) = stack.history("results")
    r1 = [f for f in result["features"] if f["robot"] == "r1"]
    assert len(r1) == 17
    assert all(f["status"] != "NOT_MEASURED" for f in r1), [
        (f["id"], f["reason"]) for f in r1 if f["status"] == "NOT_MEASURED"
    ]
    # the next cycle runs as usual on the same links
    assert stack.query("measure")["ok"]
    stack.wait_state("idle", DEADLINE_S)
    assert len(stack.history("results")) == 2


@pytest.mark.parametrize("instrument", ["tracker", "arm"])
def test_an_instrument_unplugged_for_3_s_mid_calibration_is_ridden_out(stack, instrument):
    progress: list[dict] = []
    sub = stack.session.declare_subscriber(
        stack.keys.progress, lambda s: progress.append(json.loads(s.payload.to_string()))
    )
    assert stack.query("calibrate", {"method": "posture", "robots": ["r1"]})["ok"]

    def events() -> list[dict]:
        return [p["event"] for p in list(progress) if p.get("kind") == "calibration"]

    def asked() -> bool:
        return any(
            e["kind"] == "prompt" and e["prompt"].get("instrument") == instrument for e in events()
        )

    wait_until(f"a prompt for the {instrument}", asked)
    assert control(stack, {"device": instrument, "fault": "unplugged", "on": True})["ok"]
    wait_until(
        f"the daemon sees the {instrument} go",
        lambda: not stack.query("status")["devices"][instrument]["connected"],
    )
    time.sleep(3.0)  # the outage itself (not a synchronisation)
    assert stack.query("status")["state"] == "calibrating"
    assert control(stack, {"device": instrument, "fault": "unplugged", "on": False})["ok"]
    status = stack.wait_state("idle", DEADLINE_S)
    sub.undeclare()
    assert re.match(r"calibration \d+ stored", status["reason"]), status
    rejected = [e for e in events() if e["kind"] == "rejected"]
    assert not any(f": {instrument}: " in e.get("reason", "") for e in rejected), rejected
