"""stationctl operator commands against the real API layer (`station.api.server.StationApi`)
with a scripted handler in place of the sequencer.

A Zenoh router session in-process on a free loopback port, a client session that declares the
station's entities through `StationApi`, and an event loop thread on which the handler runs
and plays its runs (a measurement cycle, a calibration with prompts), as the daemon's would.
"""

from __future__ import annotations

import argparse
import asyncio
import io
import json
import socket
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from pydantic import BaseModel

from station.api.keys import StationKeys
from station.api.models import (
    AckReply,
    CalibrateReply,
    CalibrationProgress,
    CalibrationPublication,
    CalibrationSummary,
    CycleResult,
    FeatureProgress,
    FeatureResult,
    MeasureReply,
    PromptPublication,
    ResetReply,
    State,
    StatePublication,
    StatusReply,
)
from station.api.server import StationApi
from station.cli import stationctl
from station.cli.connection import StationClient, StationError, station_id
from station.cli.live import BarWriter
from station.cli.render import SURFACE_NOTE, progress_bar, result_table
from station.daemon.sequencer import Sequencer
from station.zenoh_session import open_session

STATION = "sim1"
KEYS = StationKeys(STATION)
WAIT_S = 10.0  # generous: a loaded machine


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def feature(fid: int, status: str, dev: list[float] | None, dn: float | None, **kw: Any) -> dict:
    kind = kw.get("kind", "hole")
    return {
        "id": fid,
        "name": f"F{fid:03d}",
        "kind": kind,
        "robot": "r1",
        "posture": fid,
        "status": status,
        "reason": kw.get("reason"),
        "measured_w_mm": None if dev is None else [100.0 * fid + d for d in dev],
        "nominal_w_mm": [100.0 * fid, 0.0, 0.0],
        "deviation_w_mm": dev,
        "deviation_normal_mm": dn,
        "diameter_mm": 8.0 if kind == "hole" else None,
        "tolerance_mm": 0.5,
        "normal_tolerance_mm": 0.5,
        "calibration": {"method": "posture", "id": 3},
        "quality": {},
    }


def result(cycle: int, body: str, finished: str, features: list[dict]) -> dict:
    statuses = {f["status"] for f in features}
    verdict = "NOK" if "NOK" in statuses else "INCOMPLETE" if "NOT_MEASURED" in statuses else "OK"
    return {
        "result_id": f"{STATION}-{cycle:06d}-{body}",
        "station": STATION,
        "cycle": cycle,
        "body_id": body,
        "body_seq": cycle,
        "started": finished.replace(":41", ":00"),
        "finished": finished,
        "verdict": verdict,
        "features": features,
    }


class ScriptedStation:
    """`StationApi` on a real Zenoh session and a `Sequencer` whose command table has
    scripted handlers; the runs are played on its event loop."""

    def __init__(self, endpoint: str) -> None:
        self.endpoint = endpoint
        self.router = open_session("router", listen=[endpoint])
        self.session = open_session("client", connect=[endpoint])
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()
        self.sequencer = Sequencer(self._published)
        self.sm = self.sequencer.sm
        for name in ("measure", "calibrate", "ack", "abort", "activate", "reset"):
            self.sequencer.register(name, lambda c, name=name: self.scripted(name, c))
        self.acks: asyncio.Queue[int] = asyncio.Queue()
        self.ack_prompted = threading.Event()
        self.received: list[tuple[str, dict[str, Any]]] = []
        self.cycle = 6
        self.run_id: str | None = None
        self.store = [
            result(4, "WSM1", "2026-12-13T03:10:41.000Z", [feature(1, "OK", [0.1, 0, 0], 0.1)]),
            result(5, "WSM2", "2026-12-13T03:20:41.000Z", [feature(1, "NOK", [0.6, 0, 0], 0.6)]),
        ]
        self.tasks: set[asyncio.Future[Any]] = set()
        self.api = StationApi(
            self.session,
            STATION,
            self.loop,
            self.sequencer.handle,
            {"results": self.history},
            self.status,
        )
        self.api.declare()

    def close(self) -> None:
        async def cancel_all() -> None:
            for task in asyncio.all_tasks() - {asyncio.current_task()}:
                task.cancel()

        asyncio.run_coroutine_threadsafe(cancel_all(), self.loop).result(WAIT_S)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(WAIT_S)
        self.api.close()
        self.session.close()
        self.router.close()

    # -- the handler and the views StationApi calls --
    async def scripted(self, name: str, command: Any) -> BaseModel:
        self.received.append((name, command.model_dump(mode="json", exclude_unset=True)))
        if name == "measure":
            self.cycle += 1
            self.to(State.WAITING_FOR_BODY, f"cycle {self.cycle}")
            self.start(self._measure(self.cycle, command.body_id or "PLC0001"))
            return MeasureReply(cycle=self.cycle)
        if name == "calibrate":
            unknown = [r for r in command.robots if r not in ("r1", "r2", "r3", "r4")]
            if unknown:
                raise ValueError(f"robots: unknown robot(s) {unknown}")
            self.run_id = "cal-0001"
            self.to(State.CALIBRATING, str(command.method))
            self.start(self._calibrate(command.robots))
            return CalibrateReply(run_id=self.run_id)
        if name == "ack":
            if command.run_id != self.run_id:
                raise ValueError(f"run_id: no run {command.run_id!r}")
            self.acks.put_nowait(command.seq)
            return AckReply(acked=command.seq)
        if name == "reset":
            cleared = self.sm.reason
            self.to(State.IDLE, f"reset (was: {cleared})")
            return ResetReply(cleared=cleared)
        if name == "activate":  # a station that never answers
            await asyncio.Event().wait()
        raise ValueError(f"{name}: not scripted")

    def start(self, run: Any) -> None:
        task = self.loop.create_task(run)
        self.tasks.add(task)
        task.add_done_callback(self.tasks.discard)

    def history(self, rest: str, _params: dict) -> list[tuple[str, dict[str, Any]]]:
        body = rest.split("/", 1)[0]
        return [
            (f"{r['body_id']}/{r['result_id']}", r)
            for r in reversed(self.store)
            if body in ("**", "*", "") or r["body_id"] == body
        ]

    def status(self) -> StatusReply:
        state, reason = self.sm.snapshot()
        summary = CalibrationSummary(
            id=3,
            method="posture",
            robots=["r1"],
            version=1,
            created_utc="2026-12-13T03:00:00.000Z",
            software_version="0.1.0",
        )
        return StatusReply(
            station=STATION,
            state=state,
            reason=reason,
            cycle=self.cycle,
            run_id=self.run_id,
            prompt=None,
            devices={
                "tracker": {"device": "tracker", "connected": True, "timeouts": 0},
                "plc": {
                    "device": "plc",
                    "connected": True,
                    "timeouts": 3,
                    "reconnects": 0,
                    "last_error": "reply timeout",
                    "last_ok_monotonic_s": 12.5,
                },
                "joints": {"connected": False, "extra": {"frames": 12, "bus_errors": 0}},
            },
            devices_t="2026-12-13T04:00:00.000Z",
            calibrations={"r1": summary, "r2": None},
        )

    # -- the scripted runs (on the loop) --
    def to(self, state: State, reason: str = "") -> None:
        self.sequencer.to(state, reason)

    def _published(self, state: State, reason: str) -> None:
        publication = StatePublication(state=state, reason=reason, t="2026-12-13T04:00:00Z")
        self.api.publish(KEYS.state, publication)

    async def _measure(self, cycle: int, body: str) -> None:
        self.to(State.MEASURING, f"cycle {cycle}, body {body}")
        feats = [
            feature(1, "OK", [0.1, -0.05, 0.02], 0.08),
            feature(2, "NOK", [0.7, 0.0, 0.1], 0.65),
            feature(3, "NOT_MEASURED", None, None, kind="surface", reason="tracker: beam broken"),
        ]
        for done, f in enumerate(feats, start=1):
            progress = FeatureProgress(
                kind="feature",
                cycle=cycle,
                body_id=body,
                done=done,
                total=3,
                feature=FeatureResult.model_validate(f),
            )
            self.api.publish(KEYS.progress, progress)
        r = result(cycle, body, "2026-12-13T04:00:41.000Z", feats)
        self.store.append(r)
        self.api.publish(KEYS.results(body), CycleResult.model_validate(r))
        self.to(State.IDLE, f"cycle {cycle} done")

    async def _calibrate(self, robots: list[str]) -> None:
        assert self.run_id is not None
        prompts = [
            {"step": "fiducials", "text": "Place the SMR in fiducial nest 1", "expects": "ack"},
            {
                "step": "r1.plate",
                "text": "Probe sphere S1 with 12 points",
                "expects": "points",
                "instrument": "arm",
                "points": 12,
            },
            {"step": "r1.target", "text": "Mount the target on r1", "expects": "ack"},
        ]
        for seq, p in enumerate(prompts, start=1):
            fields = {"instrument": None, "points": None, "attempt": 1, "redo_reason": None}
            prompt = PromptPublication(run_id=self.run_id, seq=seq, action={}, **(fields | p))
            self.api.publish(KEYS.prompt, prompt)
            if p["expects"] == "ack":
                self.ack_prompted.set()
                try:
                    async with asyncio.timeout(WAIT_S):
                        got = await self.acks.get()
                except TimeoutError:
                    self.to(State.FAULT, f"no ack for prompt {seq}")
                    return
                assert got == seq
            event = {"t": "x", "kind": "result", "step": p["step"], "rms_mm": 0.012}
            progress = CalibrationProgress(kind="calibration", run_id=self.run_id, event=event)
            self.api.publish(KEYS.progress, progress)
        for robot in robots:
            summary = CalibrationSummary(
                id=9,
                method="posture",
                robots=robots,
                version=2,
                created_utc="2026-12-13T04:10:00.000Z",
                software_version="0.1.0",
            )
            self.api.publish(
                KEYS.calibration(robot), CalibrationPublication(robot=robot, calibration=summary)
            )
        self.to(State.IDLE, "calibration 9 stored")


def wait_reachable(station: ScriptedStation) -> None:
    """The queryables' declarations reach the router asynchronously: wait until they answer."""
    probe = open_session("client", connect=[station.endpoint])
    deadline = time.monotonic() + WAIT_S
    while not list(probe.get(KEYS.command("status"), payload="{}", timeout=1)):
        assert time.monotonic() < deadline, "scripted station not reachable"
        time.sleep(0.05)
    probe.close()


@pytest.fixture(scope="module")
def daemon():
    station = ScriptedStation(f"tcp/127.0.0.1:{free_port()}")
    wait_reachable(station)
    yield station
    station.close()


def ctl(daemon: ScriptedStation, *argv: str) -> int:
    return stationctl.main([argv[0], "--connect", daemon.endpoint, "--station", STATION, *argv[1:]])


def test_result_table_shows_only_the_normal_deviation_of_a_surface_point():
    hole = feature(1, "OK", [0.3, -0.4, 0.0], 0.1)
    surface = feature(2, "OK", [4.5, 1.0, 0.25], 0.25, kind="surface")
    lines = result_table(
        result(1, "WSM1", "2026-12-13T04:00:41.000Z", [hole, surface])
    ).splitlines()
    hole_row, surface_row = lines[2].split(), lines[3].split()
    assert hole_row[6:11] == ["+0.300", "-0.400", "+0.000", "+0.100", "0.500"]
    assert surface_row[6:11] == ["-", "-", "-", "+0.250", "-"]
    assert SURFACE_NOTE in lines
    only_holes = result_table(result(1, "WSM1", "2026-12-13T04:00:41.000Z", [hole]))
    assert SURFACE_NOTE not in only_holes


def test_status(daemon, capsys):
    assert ctl(daemon, "status") == 0
    out = capsys.readouterr().out
    assert "station sim1: idle" in out
    assert "tracker  connected\n" in out
    assert "plc      connected timeouts=3 last_error=reply timeout" in out
    assert "joints   DISCONNECTED extra=frames:12" in out
    assert "r2  none" in out
    assert ctl(daemon, "status", "--json") == 0
    assert json.loads(capsys.readouterr().out)["devices"]["tracker"]["connected"] is True


def test_measure_shows_progress_and_the_result_table(daemon, capsys):
    assert ctl(daemon, "measure", "--body-id", "WSM9", "--timeout", "10") == 0
    cap = capsys.readouterr()
    # progress bar on stderr (not a tty here: one line per tenth)
    assert "[##########....................] 1/3  F001 OK" in cap.err
    assert "3/3  F003 NOT_MEASURED (tracker: beam broken)" in cap.err
    assert ("measure", {"body_id": "WSM9"}) in daemon.received
    assert "NOK  body WSM9  cycle 7  1 OK, 1 NOK, 1 NOT_MEASURED" in cap.out
    row = next(line.split() for line in cap.out.splitlines() if line.startswith("2 "))
    assert row == [
        "2",
        "F002",
        "hole",
        "r1",
        "2",
        "NOK",
        "+0.700",
        "+0.000",
        "+0.100",
        "+0.650",
        "0.707",
        "0.500",
    ]
    row = next(line.split() for line in cap.out.splitlines() if line.startswith("3 "))
    assert row[5:] == [
        "NOT_MEASURED",
        "-",
        "-",
        "-",
        "-",
        "-",
        "0.500",
        "tracker:",
        "beam",
        "broken",
    ]


def test_measure_json_prints_only_the_result(daemon, capsys):
    assert ctl(daemon, "measure", "--json") == 0
    cap = capsys.readouterr()
    payload = json.loads(cap.out)
    assert payload["body_id"] == "PLC0001"
    assert payload["cycle"] == 8
    assert len(payload["features"]) == 3
    assert cap.err == ""


class EnterAfterPrompt:
    """stdin of an operator who presses Enter shortly after each "ack" prompt is published."""

    def __init__(self, daemon: ScriptedStation, presses: int) -> None:
        self.daemon, self.presses = daemon, presses

    def __iter__(self):
        for _ in range(self.presses):
            if not self.daemon.ack_prompted.wait(WAIT_S):
                return
            self.daemon.ack_prompted.clear()
            time.sleep(0.3)  # the operator reads the prompt
            yield "\n"


def test_calibrate_acks_on_enter(daemon, capsys, monkeypatch):
    daemon.ack_prompted.clear()  # set by an earlier run
    monkeypatch.setattr("sys.stdin", EnterAfterPrompt(daemon, 2))
    n_before = len([c for c in daemon.received if c[0] == "ack"])
    argv = ("calibrate", "--method", "posture", "--robots", "r1,r2", "--timeout", "10")
    assert ctl(daemon, *argv) == 0
    out = capsys.readouterr().out
    assert out.count("press Enter when done") == 2
    assert "acknowledged [1]" in out
    assert "acknowledged [3]" in out
    acks = [c for c in daemon.received if c[0] == "ack"][n_before:]
    assert acks == [
        ("ack", {"run_id": "cal-0001", "seq": 1}),
        ("ack", {"run_id": "cal-0001", "seq": 3}),
    ]
    assert "[1] fiducials: Place the SMR in fiducial nest 1" in out
    assert "[2] r1.plate: Probe sphere S1 with 12 points" in out
    assert "(answered by the arm: 12 points)" in out
    assert "r1.target: done rms_mm=0.012" in out
    assert "r1: id=9 method=posture robots=r1,r2 version=2" in out
    assert "r2: id=9 method=posture robots=r1,r2 version=2" in out


def test_calibrate_watch_leaves_the_acks_to_another_operator(daemon, capsys):
    daemon.ack_prompted.clear()

    def sim_operator() -> None:  # acknowledges inside the station, as the sim operator does
        for seq in (1, 3):
            assert daemon.ack_prompted.wait(WAIT_S)
            daemon.ack_prompted.clear()
            daemon.loop.call_soon_threadsafe(daemon.acks.put_nowait, seq)

    operator = threading.Thread(target=sim_operator)
    operator.start()
    n_before = len(daemon.received)
    argv = ("calibrate", "--method", "posture", "--robots", "r4", "--watch", "--timeout", "10")
    assert ctl(daemon, *argv) == 0
    operator.join(WAIT_S)
    out = capsys.readouterr().out
    assert not [c for c in daemon.received[n_before:] if c[0] == "ack"]
    assert "press Enter" not in out
    assert "[3] r1.target: Mount the target on r1" in out
    assert "r4: id=9 method=posture robots=r4 version=2" in out


def test_results_history(daemon, capsys):
    assert ctl(daemon, "results", "--body-id", "WSM2", "--json") == 0
    payload = json.loads(capsys.readouterr().out)
    assert [r["result_id"] for r in payload] == ["sim1-000005-WSM2"]
    assert ctl(daemon, "results", "--limit", "2") == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2
    assert "cycle 8" in lines[0]


def test_export_from_history(daemon, tmp_path, capsys):
    out = tmp_path / "r.csv"
    assert ctl(daemon, "export", "--format", "csv", "--body-id", "WSM1", "--out", str(out)) == 0
    rows = out.read_text().splitlines()
    assert rows[0].startswith("result_id,station,cycle,body_id")
    assert len(rows) == 2
    assert rows[1].startswith("sim1-000004-WSM1,sim1,4,WSM1")
    dfq = tmp_path / "r.dfq"
    assert ctl(daemon, "export", "--format", "dfq", "--body-id", "WSM2", "--out", str(dfq)) == 0
    text = dfq.read_bytes().decode()
    assert text.startswith("K0100 4\r\nK1001 sim1\r\n")
    assert "K0001/1 0.6000\r\nK0002/1 0\r\nK0004/1 13.12.2026/03:20:41\r\nK0014/1 WSM2\r\n" in text
    js = tmp_path / "r.json"
    assert ctl(daemon, "export", "--format", "json", "--out", str(js)) == 0
    ids = [r["result_id"] for r in json.loads(js.read_text())["results"]]
    assert ids == sorted(ids)  # oldest first
    assert "results written to" in capsys.readouterr().out
    assert ctl(daemon, "export", "--format", "csv", "--out", str(tmp_path / "no" / "x.csv")) == 1
    assert "--out" in capsys.readouterr().err


def test_error_replies_exit_1(daemon, capsys):
    assert ctl(daemon, "calibrate", "--method", "posture", "--robots", "r1,r9") == 1
    assert "calibrate refused: calibrate: robots: unknown robot(s) ['r9']" in (
        capsys.readouterr().err
    )
    assert ctl(daemon, "measure", "--body-id", "bad.id") == 1
    assert "measure refused: measure: payload.body_id: String should match pattern" in (
        capsys.readouterr().err
    )
    assert ctl(daemon, "abort") == 1
    assert "abort refused: abort: abort is not accepted in state idle" in capsys.readouterr().err


def test_reset_only_in_fault(daemon, capsys):
    assert ctl(daemon, "reset") == 1
    assert "reset refused: reset: reset is not accepted in state idle" in capsys.readouterr().err
    fault = "cycle 9: line_plc: connection lost"
    daemon.loop.call_soon_threadsafe(daemon.sequencer.fault, fault)
    deadline = time.monotonic() + WAIT_S
    while daemon.sm.state is not State.FAULT:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    assert ctl(daemon, "status") == 0
    assert f"station sim1: fault ({fault})" in capsys.readouterr().out
    assert ctl(daemon, "measure") == 1
    assert f"measure is not accepted in state fault ({fault})" in capsys.readouterr().err
    assert ctl(daemon, "reset") == 0
    assert f"reset: cleared {fault}" in capsys.readouterr().out
    assert daemon.sm.state is State.IDLE


def test_no_station_and_no_router(daemon, capsys):
    assert (
        stationctl.main(
            [
                "status",
                "--connect",
                daemon.endpoint,
                "--station",
                "nowhere",
                "--reply-timeout",
                "0.5",
            ]
        )
        == 1
    )
    assert f"no reply on {StationKeys('nowhere').command('status')}" in capsys.readouterr().err
    argv = [
        "results",
        "--connect",
        daemon.endpoint,
        "--station",
        "nowhere",
        "--reply-timeout",
        "0.5",
    ]
    assert stationctl.main(argv) == 1
    assert "station 'nowhere' is not running" in capsys.readouterr().err
    assert stationctl.main(["status", "--connect", f"tcp/127.0.0.1:{free_port()}"]) == 1
    assert "cannot open a Zenoh session" in capsys.readouterr().err


def test_silent_daemon_times_out(daemon):
    args = argparse.Namespace(
        station=STATION,
        connect=[daemon.endpoint],
        zenoh_config=None,
        zenoh_credentials=None,
        reply_timeout=0.3,
    )
    payload = {"robot": "r1", "calibration_id": 1, "reason": "x"}  # its handler never returns
    with StationClient(args) as client, pytest.raises(StationError, match=r"no reply .* 0\.3 s"):
        client.command("activate", payload)


def test_bad_history_body_id_is_a_usage_error(daemon, capsys):
    with pytest.raises(SystemExit):
        ctl(daemon, "results", "--body-id", "a/**")
    assert "expected 1-64 letters" in capsys.readouterr().err


def test_station_id_default(tmp_path):
    args = argparse.Namespace(station=None)
    assert station_id(args, ()) == "sim1"
    cfg = tmp_path / "station.toml"
    cfg.write_text('[station]\nid = "line4"\n')
    assert station_id(args, (tmp_path / "missing.toml", cfg)) == "line4"
    assert station_id(argparse.Namespace(station="x2"), (cfg,)) == "x2"
    Path(cfg).write_text("[station]\n")
    with pytest.raises(StationError, match=r"station\.id"):
        station_id(args, (cfg,))
    with pytest.raises(StationError, match="--station"):
        station_id(argparse.Namespace(station="a/*"), ())


def test_progress_bar_and_writer():
    assert progress_bar(0, 4) == "[" + "." * 30 + "] 0/4"
    assert progress_bar(3, 4, "F003 OK") == "[" + "#" * 22 + "." * 8 + "] 3/4  F003 OK"
    assert progress_bar(5, 0) == "[" + "." * 30 + "] 5/0"

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty = Tty()
    bar = BarWriter(tty)
    bar.update(1, 2, "F001 NOK")
    bar.update(2, 2, "F2 OK")
    bar.finish()
    first, second = progress_bar(1, 2, "F001 NOK"), progress_bar(2, 2, "F2 OK")
    assert tty.getvalue() == "\r" + first + "\r" + second.ljust(len(first)) + "\n"
    pipe = io.StringIO()
    bar = BarWriter(pipe)
    for done in range(1, 70):
        bar.update(done, 69, "")
    assert len(pipe.getvalue().splitlines()) == 11  # the first update, then one per tenth


def test_credentials_file_that_does_not_exist_is_a_clear_error(tmp_path, capsys):
    missing = tmp_path / "nowhere.credentials"
    assert stationctl.main(["status", "--zenoh-credentials", str(missing)]) == 1
    err = capsys.readouterr().err
    assert "credentials" in err
    assert str(missing) in err
