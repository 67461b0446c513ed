"""Paged results history (station/daemon/history.py): `limit` and `before` page back through
the whole store, newest first; bad parameters are refused naming the parameter."""

from __future__ import annotations

import asyncio
import json
import os
import socket
import threading
import time

import pytest
import zenoh

from station.api.keys import StationKeys
from station.api.server import StationApi
from station.daemon.history import Page, page_of, results_history
from station.store.results import ResultStore
from station.zenoh_session import open_session, run_router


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


def test_zenohs_own_parameters_are_left_to_zenoh():
    # `_anyke`: sent by a querier that accepts replies on any key (stationctl's history get)
    assert page_of({"_anyke": "", "limit": "5"}) == Page(limit=5)


def test_a_cursor_that_is_not_stored_is_refused(store):
    with pytest.raises(ValueError, match="parameter before: no stored result 'nope'"):
        results_history(store, "**", Page(before="nope"))


def test_pages_and_errors_through_the_station_api(store):
    """The daemon's queryable (StationApi) hands the selector's parameters to the history:
    a page over Zenoh, and an error reply naming a bad parameter."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    router = run_router([endpoint])
    loop = asyncio.new_event_loop()
    thread = threading.Thread(target=loop.run_forever, daemon=True)
    thread.start()
    daemon = open_session(connect=[endpoint])
    api = StationApi(
        daemon,
        "s1",
        loop,
        None,
        {"results": lambda rest, params: results_history(store, rest, page_of(params))},
        dict,
    )
    api.declare()
    client = open_session(connect=[endpoint])
    keys = StationKeys("s1")
    try:
        deadline = time.monotonic() + 20.0 * float(os.environ.get("STATION_TEST_TIME_FACTOR", "1"))
        page: list = []
        while not page and time.monotonic() < deadline:
            selector = keys.history("results") + "?limit=3;before=s1-000100-WSM1"
            replies = client.get(selector, timeout=2.0, consolidation=zenoh.ConsolidationMode.NONE)
            page = [r.ok for r in replies if r.ok]
        assert [str(s.key_expr).rsplit("/", 1)[1] for s in page] == [
            "s1-000099-WSM0", "s1-000098-WSM2", "s1-000097-WSM1"
        ]  # fmt: skip
        errors = [r.err for r in client.get(keys.history("results") + "?limit=0", timeout=2.0)]
        assert len(errors) == 1
        assert "parameter limit" in json.loads(errors[0].payload.to_string())["error"]
    finally:
        client.close()
        api.close()
        daemon.close()
        loop.call_soon_threadsafe(loop.stop)
        thread.join(5)
        router.close()
