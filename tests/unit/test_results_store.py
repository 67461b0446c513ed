"""Results store: commit before publish, outbox survives restarts, no duplicates."""

import pytest

from station.store.results import DuplicateResult, ResultStore


def test_commit_then_publish_then_mark(tmp_path):
    store = ResultStore(tmp_path / "results.sqlite")
    store.commit("s1-000001-VIN1", "VIN1", {"features": [1]})
    store.commit("s1-000002-VIN2", "VIN2", {"features": [2]})
    assert [r.result_id for r in store.pending()] == ["s1-000001-VIN1", "s1-000002-VIN2"]
    store.failed("s1-000001-VIN1", "router unreachable")
    store.published("s1-000001-VIN1")
    assert [r.result_id for r in store.pending()] == ["s1-000002-VIN2"]
    assert [r.body_id for r in store.history()] == ["VIN2", "VIN1"]
    assert store.history("VIN1")[0].payload == {"features": [1]}


def test_pending_survives_a_restart_and_ids_never_repeat(tmp_path):
    store = ResultStore(tmp_path / "results.sqlite")
    assert [store.next_cycle() for _ in range(3)] == [1, 2, 3]
    store.commit("a", "VIN1", {})
    store.close()
    again = ResultStore(tmp_path / "results.sqlite")
    assert [r.result_id for r in again.pending()] == ["a"]
    assert again.next_cycle() == 4
    with pytest.raises(DuplicateResult):
        again.commit("a", "VIN1", {})
    assert len(again.history()) == 1
