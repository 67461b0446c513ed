"""Calibration prompt pictures: the names, the prompt's field, and the committed drawings."""

from __future__ import annotations

import asyncio
import contextlib
import xml.etree.ElementTree as ET
from types import SimpleNamespace

import pytest

from drivers.errors import DeviceError
from station.api.models import PromptPublication
from station.calibration.errors import CalibrationError
from station.calibration.pictures import picture_name
from station.calibration.procedure import Procedure
from station.calibration.sensor_procedure import calibrate_sensors
from station.config import load_station_config
from station.config.calibration_postures import load_calibration_postures
from station.hmi.pictures import OUT, ROOT_CONFIG, actions, draw, drawings, load_cell, main
from station.sensorcal.board import load_board
from tests.unit.test_calibration_restore import Hands


def test_the_name_is_the_action_without_its_point_count():
    assert picture_name({"do": "place_smr", "location": ["fiducial", "2"]}) == (
        "place_smr-fiducial-2"
    )
    assert picture_name({"do": "probe", "artefact": ["key", "rod", "pin"], "points": 12}) == (
        "probe-key-rod-pin"
    )
    assert picture_name({"do": "mount", "robot": "r1", "tool": "target"}) == "mount-r1-target"
    assert picture_name({"do": "x", "path": "../../etc"}) == "x-______etc"  # never a path
    with pytest.raises(ValueError, match="'do'"):
        picture_name({"robot": "r1"})


def test_every_prompt_carries_its_picture_in_the_payload():
    proc = Procedure("run", operator=None)  # type: ignore[arg-type]  # prompt() does not use it
    p = proc.prompt("r1.arm", "Set the arm up", {"do": "move_arm", "robot": "r1"}, "arm")
    assert p.picture == "move_arm-r1"
    assert PromptPublication.model_validate(p.to_dict()).picture == "move_arm-r1"


def test_the_committed_drawings_are_those_of_the_shipped_cell():
    expected = drawings(load_cell(ROOT_CONFIG))
    committed = {f.stem: f.read_text() for f in OUT.glob("*.svg")}
    assert sorted(committed) == sorted(expected), "run: python -m station.hmi.pictures"
    stale = [name for name, svg in expected.items() if committed[name] != svg]
    assert not stale, f"stale pictures {stale}: run python -m station.hmi.pictures"
    for svg in committed.values():
        ET.fromstring(svg)  # well-formed XML


def test_each_drawing_names_its_step_and_marks_it(tmp_path):
    cell = load_cell(ROOT_CONFIG)
    names = [picture_name(a) for a in actions(cell)]
    assert len(names) == len(set(names))
    svg = draw({"do": "place_smr", "location": ["fiducial", "1"]}, cell)
    assert "fiducial nest F2" in svg
    assert "#e8710a" in svg  # the highlighted nest
    assert ">r3<" in svg  # every robot in the cell view
    with pytest.raises(ValueError, match="no drawing"):
        draw({"do": "dance"}, cell)
    (tmp_path / "gone.svg").write_text("<svg/>")
    main(["--config", str(ROOT_CONFIG), "--out", str(tmp_path)])
    assert not (tmp_path / "gone.svg").exists()
    assert sorted(f.stem for f in tmp_path.glob("*.svg")) == sorted(names)


class StuckMotion:
    """A robot that refuses to move: the procedure ends after its prompts."""

    async def move_to(self, posture: int, timeout_s: float) -> None:
        raise DeviceError("motion", "not moving in this test")


def test_every_prompt_of_a_sensor_run_names_a_shipped_drawing():
    # The sensor method's prompts all come before the first move (docs/sensor-calibration.md);
    # the run then fails and the daemon's restore asks for whatever it left off the rods.
    config = load_station_config(ROOT_CONFIG)
    robots = [r.name for r in config.robots]
    cell = SimpleNamespace(
        calibration_postures=load_calibration_postures(
            ROOT_CONFIG.parent / config.calibration_postures_file
        ),
        board=load_board(ROOT_CONFIG.parent / config.boards_file),
    )
    hands = Hands()
    proc = Procedure("sensor-prompts", hands)  # type: ignore[arg-type]
    ins = SimpleNamespace(
        motion={r: StuckMotion() for r in robots},
        counts={"moves": 0},
        away=lambda robot: contextlib.nullcontext(),
    )

    async def run() -> None:
        with pytest.raises(CalibrationError, match="not moving"):
            await calibrate_sensors(proc, ins, cell, robots)  # type: ignore[arg-type]
        await proc.restore("test")

    asyncio.run(asyncio.wait_for(run(), 30))
    names = [p.picture for p in hands.prompts]
    assert names == [f"mount-{r}-sensor-board_on_bench" for r in robots]
    missing = [n for n in names if not (OUT / f"{n}.svg").is_file()]
    assert not missing, f"no drawing for {missing}: run python -m station.hmi.pictures"
    svg = (OUT / "mount-r2-sensor-board_on_bench.svg").read_text()
    assert "board on its bench" in svg
    assert ">r2<" in svg
    assert svg.count('fill="#8a9099"') == 60  # a marker in each white square of the 12 × 10
