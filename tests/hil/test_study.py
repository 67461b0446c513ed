"""Gauge studies on the simulated cell (`station.daemon.study.StudyRun`) through the real PLC,
robot, joint and camera drivers: robot r1 with the world's true sensor pose as its pose source
and its true sensor unit as its sensor model (no calibration error: the study sees the sensor's
noise, the robot's repeatability and, re-clamped, the fixture), a few of its features, a few
runs."""

from __future__ import annotations

import asyncio

import pytest

from sim_devices.cell import vin
from station.api.models import State
from station.assembly import RobotSetup
from station.daemon.sequencer import RunFailed
from station.daemon.study import StudyRun
from station.features import FeatureList
from station.quality.studies import StudyStore
from station.sequencer.states import StateMachine

ROBOT = "r1"
RUNS = 3
N_FEATURES = 3
TIMEOUT_S = 240.0  # generous: a loaded machine


def study_run(cell, station, tmp_path, kind: str, sm: StateMachine) -> StudyRun:
    sm.to(State.WAITING_FOR_BODY, "study")
    world = cell.world
    features = FeatureList(
        body_type=station.features.body_type,
        features=station.features.for_robot(ROBOT)[:N_FEATURES],
    )
    setup = RobotSetup(
        station.drivers.robots[ROBOT],
        world.robot(ROBOT).sensor,  # the unit as it is (its sensor_truth): no sensor error
        lambda _posture, _q: world.H_w_s(ROBOT),  # the truth of the sim: no calibration error
        {"method": "truth", "id": 0},
    )
    return StudyRun(
        f"study-test-{kind}",
        kind,
        RUNS,
        2,
        station.id,
        station.drivers,
        features,
        {ROBOT: setup},
        station.config.cycle,
        StudyStore(tmp_path / "studies"),
        on_state=sm.to,  # the sequencer's transition table checks every step
        progress=lambda _p: None,
    )


def check(record: dict, kind: str) -> None:
    assert record["kind"] == kind
    assert record["runs"] == RUNS
    assert [r["result_id"] for r in record["results"]] == [
        f"study-test-{kind}-{i:03d}" for i in range(1, RUNS + 1)
    ]
    rows = {r["characteristic"]: r for r in record["rows"]}
    assert len(rows) >= N_FEATURES  # holes: .X/.Y/.Z/.N, surface points: .N
    measured = [r for r in rows.values() if r["error"] is None]
    assert measured, rows
    for r in measured:
        assert 0 < r["sigma_mm"] < 0.2
        assert r["cg"] > 0
        assert r["pct_grr"] > 0
    assert 0 < record["max_sigma_mm"] < 0.2


@pytest.mark.parametrize("kind", ["repeatability", "reproducibility"])
def test_a_study_measures_one_body_through_the_plc(sim_station, tmp_path, kind):
    asyncio.run(asyncio.wait_for(_study(sim_station, tmp_path, kind), TIMEOUT_S))


async def _study(sim_station, tmp_path, kind):
    body = vin(1)
    bodies = [body] * RUNS if kind == "reproducibility" else [body, vin(2)]
    async with sim_station([ROBOT], bodies) as (cell, station):
        sm = StateMachine()
        run = study_run(cell, station, tmp_path, kind, sm)
        reason = await run.run()
        assert reason.startswith(f"study study-test-{kind} stored: largest σ of x, y, z")
        (record,) = run.store.history()
        check(record, kind)
        assert record["body_id"] == body
        handed = [b for b, _result in cell.plc.logic.results]
        # repeatability: clamped once, measured RUNS times; reproducibility: RUNS cycles
        assert handed == ([body] if kind == "repeatability" else [body] * RUNS)
        last = "3 runs of body" if kind == "repeatability" else f"run {RUNS}/{RUNS}, body"
        assert sm.state is State.MEASURING
        assert last in sm.reason


def test_another_body_presented_ends_a_reproducibility_study(sim_station, tmp_path):
    asyncio.run(asyncio.wait_for(_wrong_body(sim_station, tmp_path), TIMEOUT_S))


async def _wrong_body(sim_station, tmp_path):
    async with sim_station([ROBOT], [vin(1), vin(2)]) as (cell, station):
        run = study_run(cell, station, tmp_path, "reproducibility", StateMachine())
        with pytest.raises(RunFailed, match=f"run 2: the line presented body {vin(2)}"):
            await run.run()
        assert run.store.history() == []
