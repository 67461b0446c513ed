"""End to end over Zenoh on 127.0.0.1: router, station-sim and stationd as processes."""

from __future__ import annotations

import json
import re
import time

import pytest
import zenoh

from station.api.codec import parse_payload
from station.api.keys import COMMANDS
from station.api.models import CalibrationHistoryEntry, CycleResult, StatusReply
from station.cli.stationctl import main as stationctl
from station.tools.launch import Stack


@pytest.fixture
def stack(tmp_path):
    """The plumbing tests' station: the world's per-unit sensor term switched off (every sensor
    its nominal file), so that a global calibration needs no sensor calibration first (with its
    own units r1's nominal-file surface points 6 and 31 find no L2 stripe)."""
    s = Stack(tmp_path, time_scale=0.005, bodies=3, sensor_units=False)
    s.start()
    yield s
    s.stop()


@pytest.fixture
def units_stack(tmp_path):
    """The station on the realistic world: each sensor its own unit."""
    s = Stack(tmp_path, time_scale=0.005, bodies=3)
    s.start()
    yield s
    s.stop()


@pytest.fixture(scope="module")
def shared_stack(tmp_path_factory):
    s = Stack(tmp_path_factory.mktemp("shared"), time_scale=0.005, bodies=3)
    s.start()
    yield s
    s.stop()


def test_calibrate_then_measure_gives_a_complete_result(stack):
    # r3 is configured for method 2c: a method 1 calibration of it must not be used
    reply = stack.query("calibrate", {"method": "posture", "robots": ["r1", "r3"]})
    assert reply["ok"], reply
    status = stack.wait_state("idle", 240)
    assert re.fullmatch(r"calibration \d+ stored", status["reason"]), status
    assert status["calibrations"]["r1"]["method"] == "posture"
    reply = stack.query("measure", {})
    assert reply["ok"]
    assert reply["cycle"] >= 1
    stack.wait_state("idle", 120)
    ((key, result),) = stack.history("results")
    assert key.endswith(f"/{result['body_id']}/{result['result_id']}")
    parse_payload(CycleResult, result)  # the payloads keep to the contract of station.api
    parse_payload(StatusReply, stack.query("status"))
    assert len(result["features"]) == 69
    by_robot = {}
    for f in result["features"]:
        by_robot.setdefault(f["robot"], []).append(f)
    # r1 is calibrated: its features are measured; the others say why they are not
    assert sum(f["status"] != "NOT_MEASURED" for f in by_robot["r1"]) >= 15
    for robot in ("r2", "r4"):
        assert all(
            f["status"] == "NOT_MEASURED" and "no active calibration" in f["reason"]
            for f in by_robot[robot]
        )
    assert all(
        "the station config asks for kinematic_compensated" in f["reason"] for f in by_robot["r3"]
    )
    assert result["verdict"] in ("NOK", "INCOMPLETE")
    ((_, calib),) = stack.history("calibration", "r1/**")
    parse_payload(CalibrationHistoryEntry, calib)
    assert len(calib["data"]["postures"]) == 17 + 1  # its features, and the drift check (900)


@pytest.mark.parametrize(
    ("command", "payload", "error"),
    [
        ("measure", b"{not json", "not JSON"),
        ("measure", {"body": "x"}, "payload.body: unknown field"),
        ("measure", {"body_id": "a/b"}, "payload.body_id: String should match pattern"),
        ("measure", {"body_id": 5}, "payload.body_id"),
        ("measure", {"schema": 2}, "payload.schema: this daemon speaks schema 1, got 2"),
        ("calibrate", {"method": "magic", "robots": ["r1"]}, "payload.method: expected one of"),
        ("calibrate", {"method": "posture", "robots": ["r9"]}, "unknown robot(s) ['r9']"),
        ("ack", {"run_id": "x", "seq": 1}, "ack is not accepted in state idle"),
        ("abort", {}, "abort is not accepted in state idle"),
        ("status", b"[1, 2]", "must be a JSON object"),
        ("status", b"x" * 70000, "over the limit"),
    ],
)
def test_bad_commands_get_error_replies_and_the_daemon_lives(shared_stack, command, payload, error):
    raw = payload if isinstance(payload, bytes) else json.dumps(payload)
    reply = shared_stack.query(command, raw=raw)
    assert reply is not None
    assert reply["ok"] is False
    assert error in reply["error"], reply["error"]
    assert shared_stack.query("status")["state"] == "idle"


def test_a_wildcard_get_carries_out_no_command(shared_stack):
    replies = {}
    keys = shared_stack.keys
    for reply in shared_stack.session.get(keys.command("*"), payload=b"{}", timeout=5.0):
        assert reply.ok is not None
        replies[str(reply.ok.key_expr)] = json.loads(reply.ok.payload.to_string())
    assert set(replies) == {keys.command(c) for c in COMMANDS}
    assert replies[keys.command("status")]["ok"] is True
    measure = replies[keys.command("measure")]
    assert measure["ok"] is False
    assert f"takes its exact key {keys.command('measure')}" in measure["error"]
    time.sleep(0.3)
    assert shared_stack.query("status")["state"] == "idle"
    assert shared_stack.history("results") == []


def test_abort_mid_cycle(stack):
    assert stack.query("calibrate", {"method": "posture", "robots": ["r1"]})["ok"]
    time.sleep(0.3)
    reply = stack.query("abort")
    assert reply["ok"]
    assert reply["aborted"] == "calibrating"
    # r1 took its shared zones for its calibration moves and the abort left it where it
    # stopped: FAULT until a reset has parked it (station/calibration/zones.py)
    status = stack.wait_state("fault", 30)
    assert "aborted, nothing stored" in status["reason"]
    assert "r1 holds" in status["reason"]
    assert stack.history("calibration") == []
    assert stack.query("reset")["ok"]
    status = stack.wait_state("idle", 30)
    assert status["reason"].startswith("reset (was: calibration"), status["reason"]


def test_a_daemon_killed_mid_calibration_restarts_in_fault_until_reset_parks_the_robot(stack):
    journal = stack.work / "var" / "sim1" / "zones_held.json"  # config station.state_dir
    assert stack.query("calibrate", {"method": "posture", "robots": ["r1"]})["ok"]
    deadline = time.monotonic() + 60
    while not journal.exists():  # r1 takes its shared zones before its first calibration move
        assert time.monotonic() < deadline, "r1 never took its zones"
        assert stack.query("status")["state"] == "calibrating"
        time.sleep(0.01)
    stack.kill_daemon()
    stack.start_daemon()
    status = stack.wait_state("fault", 30)
    assert "at start: robots left out of park" in status["reason"]
    assert "r1 holds left_middle" in status["reason"]
    assert stack.query("reset")["ok"]
    stack.wait_state("idle", 60)
    assert not journal.exists()


@pytest.fixture
def stack5(tmp_path):
    """The plumbing station with five bodies (a cycle after the interrupted one); the sim
    PLC's station watchdog at 5 s, not 1 s: a daemon starved by a CPU-bound neighbour once
    missed 1 s in the cycle after the restart (the test takes either outcome of the kill)."""
    s = Stack(
        tmp_path,
        time_scale=0.005,
        bodies=5,
        sensor_units=False,
        sim_args=("--plc-watchdog", "5"),
    )
    s.start()
    yield s
    s.stop()


def test_killed_mid_cycle_loses_and_duplicates_no_committed_result(stack5):
    stack = stack5
    assert stack.query("calibrate", {"method": "posture", "robots": ["r1"]})["ok"]
    stack.wait_state("idle", 120)  # a calibrated robot makes the cycle take its time
    for _ in range(2):
        assert stack.query("measure")["ok"]
        stack.wait_state("idle", 120)
    before = {r["result_id"] for _, r in stack.history("results")}
    assert len(before) == 2
    assert stack.query("measure")["ok"]
    stack.wait_state("measuring", 30)
    stack.kill_daemon()
    stack.start_daemon()
    after = [r["result_id"] for _, r in stack.history("results")]
    assert len(after) == len(set(after))  # nothing twice
    assert before <= set(after)  # nothing lost
    # the interrupted cycle left nothing behind
    assert len(after) == 2
    status = stack.query("status")
    if status["state"] == "fault":
        # the line PLC latched "station heartbeat lost while busy" while the daemon was down
        # (its watchdog is 1 s; a restart faster than that sees no fault): the restarted
        # daemon reports it and holds FAULT until the line clears it and an engineer resets
        assert "heartbeat lost" in status["reason"], status
        assert control(stack, {"device": "plc", "fault": "fault_code", "on": 0})["ok"]
        assert stack.query("reset")["ok"]
        status = stack.wait_state("idle", 60)
    assert status["state"] == "idle", status
    # the next cycle gets a new number, and its result is stored once
    cycles = {r["cycle"] for _, r in stack.history("results")}
    assert stack.query("measure")["ok"]
    stack.wait_state("idle", 120)
    results = [r for _, r in stack.history("results")]
    assert len(results) == 3
    (new,) = [r for r in results if r["cycle"] not in cycles]
    assert new["cycle"] > max(cycles)


def control(stack, request):
    (reply,) = stack.session.get("sim/sim1/control", payload=json.dumps(request), timeout=5.0)
    return json.loads(reply.ok.payload.to_string())


def test_a_camera_fault_mid_cycle_marks_its_features_not_measured(stack):
    assert stack.query("calibrate", {"method": "posture", "robots": ["r1"]})["ok"]
    stack.wait_state("idle", 120)
    assert control(stack, {"device": "camera.r1", "fault": "fail", "on": True})["ok"]
    assert control(stack, {"device": "camera.r9", "fault": "fail"})["ok"] is False
    assert stack.query("measure")["ok"]
    status = stack.wait_state("idle", 120)
    assert "INCOMPLETE" in status["reason"]
    ((_, result),) = stack.history("results")
    r1 = [f for f in result["features"] if f["robot"] == "r1"]
    assert len(r1) == 17
    assert all(f["status"] == "NOT_MEASURED" for f in r1)
    assert all("device fault after 3 attempts" in f["reason"] for f in r1)


def test_an_older_calibration_is_activated_explicitly(stack):
    for _ in range(2):
        assert stack.query("calibrate", {"method": "posture", "robots": ["r1"]})["ok"]
        stack.wait_state("idle", 120)
    assert stack.query("status")["calibrations"]["r1"]["id"] == 2
    reply = stack.query(
        "activate",
        {"robot": "r1", "calibration_id": 1, "reason": "calibration 2 taken with a loose nest"},
    )
    assert reply["ok"]
    assert reply["calibration"]["id"] == 1
    assert reply["calibration"]["version"] == 1
    assert stack.query("status")["calibrations"]["r1"]["id"] == 1
    bad = stack.query("activate", {"robot": "r2", "calibration_id": 1, "reason": "x"})
    assert bad["ok"] is False
    assert "does not cover robot r2" in bad["error"]
    bad = stack.query("activate", {"robot": "r9", "calibration_id": 1, "reason": "x"})
    assert bad["ok"] is False
    assert "unknown robot 'r9'" in bad["error"]
    # history: one record by its exact key, by a wildcard chunk, and a selector matching none
    (exact,) = stack.history("calibration", "r1/2")
    keys = stack.keys
    assert exact[0] == keys.history("calibration", "r1/2")
    assert exact[1]["id"] == 2
    assert [k for k, _ in stack.history("calibration", "*/1")] == [
        keys.history("calibration", "r1/1")
    ]
    below = stack.session.get(
        keys.history("calibration", "r1"), accept_replies=zenoh.ReplyKeyExpr.ANY, timeout=5.0
    )  # stationctl's form: everything below a robot (or a body id)
    assert sorted(str(r.ok.key_expr) for r in below) == [
        keys.history("calibration", "r1/1"),
        keys.history("calibration", "r1/2"),
    ]
    (err,) = list(stack.session.get(keys.history("calibration", ""), timeout=5.0))
    assert err.ok is None
    assert (
        f"records are on {keys.history('calibration', '<robot>/<cal_id>')}"
        in (json.loads(err.err.payload.to_string())["error"])
    )


def test_the_daemon_finds_a_restarted_sim_again(stack, capsys):
    """The sim serves on its previous ports (as real devices keep their addresses), so the
    running daemon reconnects every device without a restart."""

    def connected() -> dict[str, bool]:
        devices = stack.query("status")["devices"]
        return {name: bool(h["connected"]) for name, h in devices.items()}

    deadline = time.monotonic() + 20
    while not all(connected().values()) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert all(connected().values()), connected()
    stack.kill("sim")
    deadline = time.monotonic() + 10
    while all(connected().values()) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not all(connected().values())  # the daemon saw the devices go
    deadline = time.monotonic() + 10
    while connected()["line_plc"] and time.monotonic() < deadline:
        time.sleep(0.2)
    refused = stack.query("measure")
    assert refused["ok"] is False
    assert "the line PLC (line_plc) is not connected" in refused["error"]
    stack.start_sim()
    deadline = time.monotonic() + 30
    while not all(connected().values()) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert all(connected().values()), connected()
    assert stack.query("measure")["ok"]  # and it measures again (no calibration: NOT_MEASURED)
    stack.wait_state("idle", 60)
    ((_, result),) = stack.history("results")
    assert {f["status"] for f in result["features"]} == {"NOT_MEASURED"}
    first_vin_of_the_restarted_line = f"WSM{stack.bodies + 1:014d}"  # no VIN is presented twice
    assert result["body_id"] == first_vin_of_the_restarted_line
    # stationctl reads that body's history as an operator would
    argv = ["results", "--connect", stack.endpoint, "--station", "sim1", "--json"]
    assert stationctl([*argv, "--body-id", result["body_id"]]) == 0
    (listed,) = json.loads(capsys.readouterr().out)
    assert listed["result_id"] == result["result_id"]


def test_a_plc_lost_mid_cycle_is_a_fault_held_until_reset_after_it_is_back(stack):
    states: list[dict] = []
    sub = stack.session.declare_subscriber(
        stack.keys.state, lambda s: states.append(json.loads(s.payload.to_string()))
    )
    assert stack.query("calibrate", {"method": "posture", "robots": ["r1"]})["ok"]
    stack.wait_state("idle", 120)  # a calibrated robot makes the cycle take its time
    assert stack.query("measure")["ok"]
    stack.wait_state("measuring", 30)
    stack.kill("sim")  # every device: the robots' postures fail, then the PLC handshake
    status = stack.wait_state("fault", 120)
    assert "line_plc" in status["reason"], status
    # it holds: nothing starts, reset is refused while the PLC is gone and says so
    refused = stack.query("measure")
    assert refused["ok"] is False
    assert "not accepted in state fault" in refused["error"]
    refused = stack.query("reset")
    assert refused["ok"] is False, refused
    assert "line_plc not connected" in refused["error"], refused
    assert stack.query("status")["state"] == "fault"
    stack.start_sim()
    deadline = time.monotonic() + 30
    while not stack.query("status")["devices"]["line_plc"]["connected"]:
        assert time.monotonic() < deadline, "line_plc did not reconnect"
        time.sleep(0.2)
    reply = stack.query("reset")
    assert reply["ok"], reply
    assert "line_plc" in reply["cleared"], reply
    assert stack.query("status")["state"] == "idle"
    deadline = time.monotonic() + 10  # the publication and the reply travel separately
    while not (states and states[-1]["state"] == "idle"):
        assert time.monotonic() < deadline, states
        time.sleep(0.05)
    sub.undeclare()
    faults = [s for s in states if s["state"] == "fault"]
    assert faults
    assert "line_plc" in faults[0]["reason"]
    assert states[-1]["state"] == "idle"
    assert "reset" in states[-1]["reason"]


@pytest.mark.slow  # the sensor procedure renders 30 board frames (~2 min on two loaded cores)
@pytest.mark.timeout(1500)
def test_sensor_then_global_calibration_and_results_name_the_sensor_calibration(units_stack):
    stack = units_stack
    status = stack.query("status")
    assert status["sensor_calibrations"]["r1"] is None
    assert (
        "r1: no sensor calibration; the vision uses the nominal sensor file" in status["warnings"]
    )
    assert stack.query("calibrate", {"method": "sensor", "robots": ["r1"]})["ok"]
    status = stack.wait_state("idle", 1200)
    assert re.fullmatch(r"calibration \d+ stored", status["reason"]), status
    sensor = status["sensor_calibrations"]["r1"]
    assert sensor["method"] == "sensor"
    assert status["calibrations"]["r1"] is None
    assert not [w for w in status["warnings"] if w.startswith("r1:")]
    assert stack.query("calibrate", {"method": "posture", "robots": ["r1"]})["ok"]
    status = stack.wait_state("idle", 240)
    assert status["calibrations"]["r1"]["method"] == "posture"
    assert status["sensor_calibrations"]["r1"]["id"] == sensor["id"]
    assert stack.query("measure", {})["ok"]
    stack.wait_state("idle", 120)
    ((_key, result),) = stack.history("results")
    r1 = [f for f in result["features"] if f["robot"] == "r1" and f["calibration"]]
    assert r1
    assert all(f["calibration"]["sensor_calibration"] == sensor["id"] for f in r1)
