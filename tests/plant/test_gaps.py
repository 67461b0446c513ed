"""Missed results told from cycle numbers (station.plant.gaps), pure."""

from __future__ import annotations

from station.plant.gaps import MAX_TRACKED, CycleGaps


def test_consecutive_cycles_and_a_first_sighting_flag_nothing():
    g = CycleGaps()
    assert g.committed(g.take(), [("a", 7), ("a", 8), ("b", 1)]) == {}
    assert g.committed(g.take(), [("a", 9), ("a", 9), ("b", 2)]) == {}  # a re-delivery too


def test_a_skipped_cycle_flags_its_station_once():
    g = CycleGaps()
    g.committed(g.take(), [("a", 1), ("b", 1)])
    assert g.committed(g.take(), [("a", 4), ("b", 2)]) == {"a": 2}
    assert g.committed(g.take(), [("a", 5)]) == {}  # flagged once; the backfill brings 2, 3


def test_a_cycle_in_a_batch_taken_earlier_and_still_in_flight_is_waited_for():
    g = CycleGaps()
    g.committed(g.take(), [("a", 1)])
    early, late = g.take(), g.take()  # two writers: `early` holds cycle 2, `late` cycle 3
    assert g.committed(late, [("a", 3)]) == {}
    assert g.committed(early, [("a", 2)]) == {}


def test_a_cycle_missing_from_every_earlier_batch_is_flagged_once_they_are_in():
    g = CycleGaps()
    g.committed(g.take(), [("a", 1)])
    early, late = g.take(), g.take()
    assert g.committed(late, [("a", 4)]) == {}  # 2 and 3 may be in `early`
    assert g.committed(early, [("a", 2)]) == {"a": 3}  # 3 is not


def test_a_new_counter_or_a_long_jump():
    g = CycleGaps()
    g.committed(g.take(), [("a", 5000)])
    assert g.committed(g.take(), [("a", 1)]) == {}  # a new store: counting again from 1
    assert g.committed(g.take(), [("a", 3 + MAX_TRACKED)]) == {"a": 2}  # not one by one
    assert g.committed(g.take(), [("a", 4 + MAX_TRACKED)]) == {}
