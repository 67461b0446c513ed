"""Approach postures: the numbering rule, the taught table of config/sim/programs.toml against
its generator and the joint limits, and `ApproachMotion`'s "via, then posture"."""

from __future__ import annotations

import asyncio
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from drivers.errors import DeviceReportedError
from drivers.robot_motion.registers import (
    ALARM_COLLISION,
    ALARM_POSTURE_NOT_TAUGHT,
    RobotState,
    RobotStatus,
)
from station.approach import (
    APPROACH_DELTA_DEG,
    ApproachMotion,
    ApproachNotTaught,
    approach_posture,
)
from station.config import load_station_config
from station.kinematics.robot_model import load_robot_model
from station.tools.cell_layout import load_cell_layout
from station.tools.offline_programming import PostureError, approach_program_for

CONFIG = Path(__file__).resolve().parents[2] / "config"
WORLD = CONFIG / "sim" / "world.toml"
TAUGHT = ("postures", "calibration_postures", "reference_postures")


def test_the_numbering_rule():
    assert approach_posture(1) == 30001
    assert approach_posture(3015) == 33015
    assert approach_posture(29999) == 59999
    for bad in (0, 30000, 30001, 65535):
        with pytest.raises(ValueError, match=rf"posture {bad}: only postures 1\.\.29999"):
            approach_posture(bad)


def test_every_taught_posture_has_its_approach_one_delta_below_on_every_joint():
    programs = tomllib.loads((CONFIG / "sim" / "programs.toml").read_text())
    taught = {(r["robot"], r["posture"]): r["joints_deg"] for t in TAUGHT for r in programs[t]}
    vias = {(r["robot"], r["approaches"]): r for r in programs["approach_postures"]}
    assert set(vias) == set(taught)
    model = load_robot_model(CONFIG / "robots" / "up50n.toml")
    for key, row in vias.items():
        assert row["posture"] == approach_posture(key[1])
        hop = np.array(taught[key]) - np.array(row["joints_deg"])
        np.testing.assert_allclose(hop, APPROACH_DELTA_DEG, atol=2e-6)  # 6 decimals in the file
        q = model.joints_from_controller(np.radians(row["joints_deg"]))
        assert np.all(q >= model.q_min_rad), key
        assert np.all(q <= model.q_max_rad), key


def test_the_approach_table_is_what_the_generator_makes():
    layout = load_cell_layout(WORLD)
    programs = tomllib.loads((CONFIG / "sim" / "programs.toml").read_text())
    stored = programs["approach_postures"]
    for robot in layout.robots:
        mine = sorted(
            (r for t in TAUGHT for r in programs[t] if r["robot"] == robot.name),
            key=lambda r: r["posture"],
        )
        made = approach_program_for(robot, mine, WORLD.parent)
        assert made == [r for r in stored if r["robot"] == robot.name]


def test_an_approach_outside_the_joint_limits_is_named():
    robot = load_cell_layout(WORLD).robots[0]
    model = load_robot_model(WORLD.parent / robot.model_file)
    q = np.degrees(model.joints_to_controller(model.q_min_rad.copy()))
    row = {"robot": robot.name, "posture": 7, "joints_deg": list(q)}
    with pytest.raises(PostureError, match=r"r1: posture 7: its approach .* joint limits"):
        approach_program_for(robot, [row], WORLD.parent)


class FakeMotion:
    """Records the postures moved to; raises the alarm `fails[posture]` on a START."""

    name = "motion_r1"
    connected = True
    reconnecting = False
    fault = None

    def __init__(self, fails: dict[int, int] | None = None) -> None:
        self.moves: list[int] = []
        self.fails = fails or {}

    async def move_to(self, posture: int, timeout_s: float) -> RobotStatus:
        if posture in self.fails:
            code = self.fails[posture]
            raise DeviceReportedError(self.name, str(code), "alarm")
        self.moves.append(posture)
        return RobotStatus(RobotState.IN_POSITION, 0, posture, posture, 1, 1)


def test_a_move_goes_via_the_approach_posture():
    inner = FakeMotion()
    motion = ApproachMotion(inner)  # type: ignore[arg-type]
    status = asyncio.run(motion.move_to(12, 5.0))
    assert inner.moves == [30012, 12]
    assert status.current_posture == 12
    assert motion.name == "motion_r1"


def test_an_approach_not_taught_is_a_clear_error_and_other_alarms_pass_unchanged():
    inner = FakeMotion({30012: ALARM_POSTURE_NOT_TAUGHT})
    with pytest.raises(ApproachNotTaught, match=r"posture 12: its approach posture 30012 is not"):
        asyncio.run(ApproachMotion(inner).move_to(12, 5.0))  # type: ignore[arg-type]
    assert inner.moves == []
    inner = FakeMotion({30012: ALARM_COLLISION})
    with pytest.raises(DeviceReportedError) as info:
        asyncio.run(ApproachMotion(inner).move_to(12, 5.0))  # type: ignore[arg-type]
    assert not isinstance(info.value, ApproachNotTaught)


def test_the_station_plays_approaches_by_default_and_the_switch_turns_them_off(tmp_path):
    from station.devices import build_drivers
    from tests.hil.conftest import NOWHERE

    on = build_drivers(load_station_config(CONFIG / "station.toml"), CONFIG, NOWHERE)
    assert all(isinstance(r.motion, ApproachMotion) for r in on.robots.values())
    text = (CONFIG / "station.toml").read_text()
    assert "approach_postures = true" in text
    shutil.copytree(CONFIG, tmp_path / "config")
    copy = tmp_path / "config" / "station.toml"
    copy.write_text(text.replace("approach_postures = true", "approach_postures = false"))
    config = load_station_config(copy)
    off = build_drivers(config, copy.parent, NOWHERE)
    assert not any(isinstance(r.motion, ApproachMotion) for r in off.robots.values())
