"""The sim's own zone check (sim_devices/zone_watch.py) on a made-up geometry: the flange point
is the first three controller joints read as mm."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_devices.zone_watch import SimZone, ZoneWatch, load_zones

ZONE = SimZone("mid", ("a", "b"), np.zeros(3), np.full(3, 100.0), 10.0)
OUT_A = np.array([-500.0, 50, 50, 0, 0, 0])
OUT_B = np.array([600.0, 50, 50, 0, 0, 0])
IN = np.array([50.0, 50, 50, 0, 0, 0])


def watch() -> ZoneWatch:
    return ZoneWatch([ZONE], lambda _robot, q: np.atleast_2d(q)[:, :3].copy(), samples=11)


def test_two_robots_in_the_zone_at_once_is_one_violation():
    w = watch()
    w.stands("a", OUT_A, 0.0)
    w.stands("b", OUT_B, 0.0)
    w.moved("a", OUT_A, IN, 1.0, 2.0)  # a is in from about 1.9 s on
    w.moved("b", OUT_B, IN, 1.5, 2.5)  # b from about 2.4 s
    assert w.check(2.0) == 0  # the overlap has not begun yet
    assert w.check(3.0) == 1
    assert w.log[0]["robots"] == ["a", "b"]
    assert w.log[0]["zone"] == "mid"
    assert w.check(4.0) == 1  # counted once
    assert w.stays == 2


def test_one_after_the_other_is_no_violation():
    w = watch()
    w.stands("a", OUT_A, 0.0)
    w.stands("b", OUT_B, 0.0)
    w.moved("a", OUT_A, IN, 1.0, 2.0)
    w.moved("a", IN, OUT_A, 3.0, 4.0)  # leaves in the first part of the move
    w.moved("b", OUT_B, IN, 3.6, 4.6)  # enters at the end of its move, after a has left
    w.moved("b", IN, OUT_B, 5.0, 6.0)
    assert w.check(10.0) == 0
    assert w.stays == 4


def test_crossing_the_zone_during_a_move_counts():
    w = watch()
    w.stands("b", IN, 0.0)  # parked in the zone
    w.stands("a", OUT_A, 0.0)
    w.moved("a", OUT_A, np.array([500.0, 50, 50, 0, 0, 0]), 1.0, 2.0)  # through it and out
    assert w.check(2.5) == 1


def test_a_move_stopped_short_cuts_the_stays_of_its_path():
    w = watch()
    w.stands("b", IN, 0.0)
    w.stands("a", OUT_A, 0.0)
    w.moved("a", OUT_A, IN, 1.0, 2.0)
    w.stands("a", np.array([-300.0, 50, 50, 0, 0, 0]), 1.2)  # alarm: stops well outside
    assert w.check(5.0) == 0


def test_load_zones_names_the_bad_key(tmp_path):
    path = tmp_path / "motion.toml"
    path.write_text('[[zones]]\nname = "z"\nrobots = ["a", "b"]\nx_mm = [0, 1]\ny_mm = [0, 1]\n')
    with pytest.raises(ValueError, match=r"zones\[0\]: missing key 'z_mm'"):
        load_zones(path)
    path.write_text(
        '[[zones]]\nname = "z"\nrobots = ["a", "b"]\nx_mm = [1, 0]\ny_mm = [0, 1]\n'
        "z_mm = [0, 1]\nclearance_mm = 0\n"
    )
    with pytest.raises(ValueError, match=r"\[min, max\]"):
        load_zones(path)


def test_the_shipped_zones_load():
    from pathlib import Path

    zones = load_zones(Path(__file__).resolve().parents[2] / "config/sim/motion.toml")
    assert {z.name for z in zones} == {"left_middle", "right_middle"}
    assert all(math.isfinite(z.clearance_mm) for z in zones)
