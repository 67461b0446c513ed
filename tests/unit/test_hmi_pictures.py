"""Calibration prompt pictures: the names, the prompt's field, and the committed drawings."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from station.api.models import PromptPublication
from station.calibration.pictures import picture_name
from station.calibration.procedure import Procedure
from station.hmi.pictures import OUT, ROOT_CONFIG, actions, draw, drawings, load_cell, main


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
