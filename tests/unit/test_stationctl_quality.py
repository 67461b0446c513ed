"""`stationctl report | spc | study` against the real API layer: the scripted station of
test_stationctl_ops with a history of 30 results (the last one shifted) and a scripted study."""

from __future__ import annotations

import asyncio
import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest

from station.api.models import State, StudyReply
from station.api.server import StationApi
from station.quality.studies import CSV_FIELDS, study_record
from tests.unit.test_stationctl_ops import (
    STATION,
    WAIT_S,
    ScriptedStation,
    ctl,
    feature,
    free_port,
    result,
    wait_reachable,
)

N_RESULTS = 30


def history() -> list[dict]:
    rng = np.random.default_rng(17)
    out = []
    for i in range(N_RESULTS):
        dx = 8.0 * 0.01 if i == N_RESULTS - 1 else float(rng.normal(0.0, 0.01))
        dev = [dx, float(rng.normal(0, 0.01)), float(rng.normal(0, 0.01))]
        finished = f"2026-12-13T{3 + i // 60:02d}:{i % 60:02d}:41.000Z"
        feats = [feature(1, "OK", dev, float(rng.normal(0, 0.01)))]
        out.append(result(10 + i, f"WSM{i:04d}", finished, feats))
    return out


class ScriptedStudies:
    """`cmd/study` played like the daemon's: state reasons naming the study and each run, the
    record on history/studies/<study_id> once idle."""

    def __init__(self, station: ScriptedStation) -> None:
        self.station, self.records = station, []

    async def handle(self, command) -> StudyReply:
        if command.runs < 3:
            raise ValueError(f"runs: {command.runs}, a {command.kind} study needs at least 3")
        sid = f"study-{len(self.records) + 1:04d}"
        self.station.to(State.WAITING_FOR_BODY, f"study {sid} ({command.kind})")
        self.station.start(self._run(sid, command))
        return StudyReply(study_id=sid, kind=command.kind, runs=command.runs)

    async def _run(self, sid: str, command) -> None:
        rng = np.random.default_rng(3)
        results = []
        self.station.to(State.MEASURING, f"study {sid}: {command.runs} runs of body WSM7")
        for i in range(1, command.runs + 1):
            dev = list(rng.normal(0, 0.02, 3))
            f = feature(1, "OK", dev, float(dev[0]))
            results.append(result(i, "WSM7", f"2026-12-13T05:00:{i:02d}.000Z", [f]))
            await asyncio.sleep(0)
        for i, r in enumerate(results, start=1):
            r["result_id"] = f"{sid}-{i:03d}"
        loads = ["load"] * len(results)
        t = "2026-12-13T05:00:00.000Z"
        self.records.append(study_record(sid, command.kind, "WSM7", results, loads, 3, t, t))
        self.station.to(State.IDLE, f"study {sid} stored: largest σ")

    def history(self, rest: str, _params: dict) -> list[tuple[str, dict]]:
        sid = rest.split("/", 1)[0]
        return [(r["study_id"], r) for r in self.records if sid in ("**", "*", r["study_id"])]


@pytest.fixture(scope="module")
def daemon():
    station = ScriptedStation(f"tcp/127.0.0.1:{free_port()}")
    station.store = history()
    studies = ScriptedStudies(station)
    station.sequencer.register("study", studies.handle)
    station.api.close()
    station.api = StationApi(
        station.session,
        STATION,
        station.loop,
        station.sequencer.handle,
        {"results": station.history, "studies": studies.history},
        station.status,
    )
    station.api.declare()
    wait_reachable(station)
    yield station
    station.close()


def test_report_writes_html_and_png(daemon, tmp_path, capsys):
    last = f"WSM{N_RESULTS - 1:04d}"
    assert ctl(daemon, "report", "--body-id", last, "--out", str(tmp_path)) == 0
    out = capsys.readouterr().out.splitlines()
    paths = dict(line.split(": ", 1) for line in out)
    assert set(paths) == {"html", "png"}
    html = Path(paths["html"]).read_text(encoding="utf-8")
    assert last in html
    assert "F001.X" in html
    assert Path(paths["png"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_of_an_unknown_body_is_an_error(daemon, tmp_path, capsys):
    assert ctl(daemon, "report", "--body-id", "NOPE", "--out", str(tmp_path)) == 1
    assert "body NOPE: no result in the history" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_spc_json_limits_capability_and_the_shift(daemon, capsys):
    assert ctl(daemon, "spc", "--feature", "F001", "--json") == 0
    rows = {r["characteristic"]: r for r in json.loads(capsys.readouterr().out)}
    assert set(rows) == {"F001.X", "F001.Y", "F001.Z", "F001.N"}
    x = rows["F001.X"]
    values = [r["features"][0]["deviation_w_mm"][0] for r in history()]
    assert x["n"] == N_RESULTS
    assert x["limits"]["centre_mm"] == pytest.approx(np.mean(values[:20]))
    mr = np.abs(np.diff(values[:20])).mean()
    assert x["limits"]["sigma_within_mm"] == pytest.approx(mr / 1.128)
    assert x["capability"]["cp"] == pytest.approx(1.0 / (6 * mr / 1.128))
    fired = [(a["rule"], a["body_id"]) for a in x["alarms"] if a["chart"] == "I"]
    assert (1, f"WSM{N_RESULTS - 1:04d}") in fired  # 8σ at the last body


def test_spc_text_and_one_characteristic(daemon, capsys):
    assert ctl(daemon, "spc", "--feature", "F001.X", "--rules", "1") == 0
    out = capsys.readouterr().out
    assert out.startswith("F001.X  (LSL -0.500, USL +0.500 mm; 30 values")
    assert "I rule 1 (1 point beyond 3σ): WSM0029" in out
    assert "F001.Y" not in out


def test_spc_errors(daemon, capsys):
    assert ctl(daemon, "spc", "--feature", "F999") == 1
    assert "--feature F999: no such feature or characteristic" in capsys.readouterr().err
    assert ctl(daemon, "spc", "--feature", "F001", "--baseline", "40", "--json") == 0
    rows = json.loads(capsys.readouterr().out)
    assert all(r["limits"] is None and "baseline needs 40" in r["reason"] for r in rows)
    with pytest.raises(SystemExit):
        ctl(daemon, "spc", "--feature", "F001", "--baseline", "5")
    with pytest.raises(SystemExit):
        ctl(daemon, "spc", "--feature", "F001", "--rules", "1,9")


def test_study_follows_the_runs_and_prints_and_exports_the_record(daemon, tmp_path, capsys):
    out_csv = tmp_path / "study.csv"
    argv = ["study", "repeatability", "--runs", "5", "--out", str(out_csv), "--format", "csv"]
    argv += ["--timeout", str(WAIT_S)]
    assert ctl(daemon, *argv) == 0
    captured = capsys.readouterr()
    assert "study-0001 started on station sim1" in captured.err
    assert "study study-0001: 5 runs of body WSM7" in captured.err
    lines = captured.out.splitlines()
    assert lines[0] == "study-0001: repeatability of body WSM7, 5 runs (1 loads)"
    assert "the paper's table 2 (body not moved): 0.07 mm" in lines[1]
    row = next(line for line in lines if line.startswith("F001.X"))
    values = [r["features"][0]["deviation_w_mm"][0] for r in daemon_records(daemon)[-1]]
    assert f"{np.std(values, ddof=1):7.4f}" in row
    rows = list(csv.DictReader(io.StringIO(out_csv.read_text())))
    assert tuple(rows[0]) == CSV_FIELDS
    assert {r["characteristic"] for r in rows} == {"F001.X", "F001.Y", "F001.Z", "F001.N"}
    argv = ["study", "reproducibility", "--runs", "3", "--json", "--timeout", str(WAIT_S)]
    assert ctl(daemon, *argv) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["kind"] == "reproducibility"
    assert "results" not in record


def daemon_records(daemon) -> list[list[dict]]:
    (handler,) = [s.handler for n, s in daemon.sequencer.commands.items() if n == "study"]
    return [r["results"] for r in handler.__self__.records]


def test_too_few_runs_is_refused(daemon, capsys):
    assert ctl(daemon, "study", "repeatability", "--runs", "2") == 1
    assert "study refused: study: runs: 2, a repeatability study needs at least 3" in (
        capsys.readouterr().err
    )
