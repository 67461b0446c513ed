"""Paged results history (station/daemon/history.py): `limit` and `before` page back through
the whole store, newest first; bad parameters are refused naming the parameter."""

from __future__ import annotations

import pytest

from station.daemon.history import Page, page_of, results_history
from station.store.results import ResultStore


@pytest.fixture
def store(tmp_path):
    s = ResultStore(tmp_path / "results.sqlite")
    for i in range(1, 251):
        body = f"WSM{i % 3}"
        s.commit(f"s1-{i:06d}-{body}", body, {"schema": 1, "cycle": i, "body_id": body})
    yield s
    s.close()


def test_pages_back_through_every_result_newest_first(store):
    assert len(results_history(store, "**")) == 100  # no parameters: the newest 100
    seen, before = [], None
    while True:
        page = results_history(
            store, "**", page_of({"limit": "40", **({"before": before} if before else {})})
        )
        seen += [p["cycle"] for _, p in page]
        if len(page) < 40:
            break
        before = page[-1][0].split("/")[1]
    assert seen == list(range(250, 0, -1))


def test_a_body_pages_too(store):
    first = results_history(store, "WSM1/**", Page(limit=5))
    assert [p["cycle"] for _, p in first] == [250, 247, 244, 241, 238]
    cursor = first[-1][0].split("/")[1]
    nxt = results_history(store, "WSM1/**", Page(limit=2, before=cursor))
    assert [p["cycle"] for _, p in nxt] == [235, 232]


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"limit": "0"}, "parameter limit"),
        ({"limit": "1001"}, "parameter limit"),
        ({"limit": "x"}, "parameter limit"),
        ({"before": ""}, "parameter before"),
        ({"since": "2026-01-01"}, "unknown parameter 'since'"),
    ],
)
def test_bad_parameters_are_refused_by_name(params, message):
    with pytest.raises(ValueError, match=message):
        page_of(params)


def test_a_cursor_that_is_not_stored_is_refused(store):
    with pytest.raises(ValueError, match="parameter before: no stored result 'nope'"):
        results_history(store, "**", Page(before="nope"))
