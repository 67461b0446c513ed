"""The cycle holds the interlock: two robots sharing zones are never both in one (checked by a
fake cell that tracks where each robot's moves and stops put it, and from the guard's log),
postures run in the guard's order, and every zone is given back when a robot fails."""

from __future__ import annotations

import asyncio
from types import SimpleNamespace

import numpy as np
import pytest

from drivers.errors import DeviceError
from station.config import CycleSection
from station.daemon import cycle
from station.features import Feature
from station.sequencer.guard import ZoneGuard, posture_plan
from station.sequencer.interlock import Zone, ZoneInterlock

TIMEOUT_S = 30.0  # generous on a loaded machine
ZONES_BY_POSTURE = {"r1": {2: ["mid"], 3: ["mid"]}, "r2": {1: ["mid"], 2: ["mid"]}}


class Cell:
    """Where the robots are: a move occupies the zones of the posture left and of the one
    reached, a stop those of its posture; records any zone two robots occupy at once."""

    def __init__(self) -> None:
        self.at: dict[str, set[str]] = {"r1": set(), "r2": set()}
        self.clashes: list[tuple[str, set[str]]] = []
        self.visits: dict[str, list[int]] = {"r1": [], "r2": []}

    def occupy(self, robot: str, zones: set[str]) -> None:
        self.at[robot] = zones
        other = self.at["r2" if robot == "r1" else "r1"]
        if zones & other:
            self.clashes.append((robot, zones & other))


class Linked:
    """A device whose link never drops (what the cycle's outage ride-through asks of it)."""

    name = "fake"
    connected = True

    async def wait_connected(self, _timeout_s: float) -> None:
        return None


class Motion(Linked):
    def __init__(self, cell: Cell, robot: str, fail_at: int | None, error: Exception) -> None:
        self.cell, self.robot, self.fail_at, self.error = cell, robot, fail_at, error
        self.posture = 0

    async def move_to(self, posture: int, _timeout_s: float) -> None:
        zones = ZONES_BY_POSTURE[self.robot]
        if posture == self.fail_at:
            raise self.error
        self.cell.occupy(self.robot, set(zones.get(self.posture, [])) | set(zones.get(posture, [])))
        await asyncio.sleep(0.01)  # moving
        self.posture = posture
        self.cell.occupy(self.robot, set(zones.get(posture, [])))
        self.cell.visits[self.robot].append(posture)


class Camera(Linked):
    async def capture(self, _timeout_s: float, _exposure_us: float):
        await asyncio.sleep(0.005)
        return SimpleNamespace(image=np.zeros((2, 2), np.uint8))


class Vision:
    async def measure(self, robot, image, feature, H_w_s, calibration, sensor=None):
        await asyncio.sleep(0)
        return {"id": feature.id, "robot": robot, "posture": feature.posture, "status": "OK"}


async def fake_joints(_reader, _t, _timeout):
    return SimpleNamespace(q_rad=np.zeros(6), q_deg=np.zeros(6))


def feature(fid: int, robot: str, posture: int) -> Feature:
    return Feature(
        id=fid,
        name=f"f{fid}",
        kind="surface",
        robot=robot,
        posture=posture,
        nominal_mm=(0.0, 0.0, 0.0),
        normal=(0.0, 0.0, 1.0),
        tolerance_mm=1.0,
        normal_tolerance_mm=1.0,
    )


def setup(cell: Cell, robot: str, fail_at: int | None = None, error: Exception | None = None):
    motion = Motion(cell, robot, fail_at, error or DeviceError(f"motion_{robot}", "alarm"))
    drivers = SimpleNamespace(motion=motion, joints=Linked(), camera=Camera())
    sensor = SimpleNamespace(exposure=SimpleNamespace(exposure_us=100.0))
    return SimpleNamespace(
        drivers=drivers,
        sensor=sensor,
        poses=lambda p, q: np.eye(4),
        calibration={},
        uncertainty=None,  # no U95 in this fake cell
    )


def run_robots(cell: Cell, guard: ZoneGuard, fail_r1: int | None = None, error=None):
    setups = {"r1": setup(cell, "r1", fail_r1, error), "r2": setup(cell, "r2")}
    features = {
        "r1": [feature(1, "r1", 1), feature(2, "r1", 2), feature(3, "r1", 3), feature(4, "r1", 4)],
        "r2": [feature(5, "r2", 1), feature(6, "r2", 2), feature(7, "r2", 3)],
    }
    cfg = CycleSection(retries=0)

    async def both():
        async with asyncio.timeout(TIMEOUT_S):
            return await asyncio.gather(
                *(
                    cycle.measure_robot(
                        setups[r], features[r], cfg, lambda _r: None, Vision(), guard
                    )
                    for r in ("r1", "r2")
                ),
                return_exceptions=True,
            )

    return asyncio.run(both())


def holders_overlap(log) -> list:
    """From the guard's log: a zone taken by one robot while another holds it."""
    holder, bad = {}, []
    for _t, robot, action, zone in sorted(log, key=lambda e: (e[0], e[2] == "take")):
        if action == "take":
            if holder.get(zone) not in (None, robot):
                bad.append((robot, zone))
            holder[zone] = robot
        else:
            holder.pop(zone, None)
    return bad


@pytest.fixture(autouse=True)
def no_can(monkeypatch):
    monkeypatch.setattr(cycle, "settled_joints", fake_joints)


def make_guard(orders):
    interlock = ZoneInterlock([Zone("mid", ("r1", "r2"), (0, 0, 0), (1, 1, 1), 0.0)])
    return ZoneGuard.build(interlock, orders, ZONES_BY_POSTURE)


def test_two_robots_never_share_a_zone_and_follow_the_guards_order():
    cell = Cell()
    guard = make_guard({"r1": [1, 3, 2, 4], "r2": [2, 1, 3]})
    r1, r2 = run_robots(cell, guard)
    assert cell.clashes == []
    assert holders_overlap(guard.log) == []
    assert cell.visits == {"r1": [1, 3, 2, 4], "r2": [2, 1, 3]}
    assert [f["posture"] for f in r1] == [1, 3, 2, 4]
    assert len(r2) == 3
    assert guard.interlock.holders == {}
    assert {e[2] for e in guard.log} == {"take", "give"}


def test_without_the_guard_the_fake_cell_sees_the_clash():
    """The check can fail: the same programs without an interlock collide in the fake cell."""
    cell = Cell()
    interlock = ZoneInterlock([Zone("mid", ("r1", "r2"), (0, 0, 0), (1, 1, 1), 0.0)])
    guard = ZoneGuard(interlock, {})  # no lock steps: nothing is taken
    run_robots(cell, guard)
    assert cell.clashes


def test_a_device_fault_in_a_zone_posture_is_not_measured_and_the_zone_given_back():
    cell = Cell()
    guard = make_guard({"r1": [1, 2, 3, 4], "r2": [1, 2, 3]})
    r1, r2 = run_robots(cell, guard, fail_r1=3)
    assert r1[2]["status"] == "NOT_MEASURED"
    assert "alarm" in r1[2]["reason"]
    assert len(r2) == 3
    assert guard.interlock.holders == {}


def test_a_robot_whose_run_breaks_inside_a_zone_gives_it_back():
    """r1 raises (an internal error, as an abort's cancellation would) holding "mid": r2,
    which needs "mid" later, still gets it and ends."""
    cell = Cell()
    guard = make_guard({"r1": [1, 2, 3, 4], "r2": [1, 2, 3]})
    r1, r2 = run_robots(cell, guard, fail_r1=3, error=RuntimeError("a bug"))
    assert isinstance(r1, RuntimeError)
    assert len(r2) == 3
    assert cell.visits["r2"] == [1, 2, 3]
    assert guard.interlock.holders == {}
    assert ("r1", "give", "mid") in [e[1:] for e in guard.log]


def test_a_program_ending_in_a_zone_is_refused_naming_the_posture():
    with pytest.raises(ValueError, match="posture 2 is the last"):
        posture_plan([1, 2], {2: ["mid"]})


def test_the_station_zone_plan_orders_every_feature_posture_and_shares_zones_rightly():
    from pathlib import Path

    from station.features import load_features
    from station.sequencer.guard import load_zone_plan

    root = Path(__file__).resolve().parents[2]
    plan = load_zone_plan(root / "config/zone_plan.toml")
    features = load_features(root / "config/features.toml")
    for robot, steps in plan.steps.items():
        assert set(steps) == {f.posture for f in features.for_robot(robot)}
        taken = {z for s in steps.values() for z in s.take}
        assert taken
        assert all(robot in plan.zones[z] for z in taken)
    assert plan.guard().interlock.holders == {}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("schema_version = 2", "schema_version"),
        ("schema_version = 1\nzones = []", "missing key 'robots'"),
        (
            'schema_version = 1\n[[zones]]\nname = "a"\nrobots = ["r1", "r2"]\n[[robots]]\n'
            'name = "r1"\n[[robots.steps]]\nposture = 1\ntake = ["b"]\ngive = []',
            r"robots\[0\].steps\[0\]: unknown zones \['b'\]",
        ),
    ],
)
def test_a_bad_zone_plan_names_the_key(tmp_path, text, message):
    from station.sequencer.guard import load_zone_plan

    path = tmp_path / "plan.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        load_zone_plan(path)
