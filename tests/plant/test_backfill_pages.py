"""How far a backfill pages back (Collector._backfill_results), with the station's history and
the database's known ids stood in for: pure, no Zenoh, no PostgreSQL."""

from __future__ import annotations

import json

import pytest

from station.plant import keys
from station.plant.collector import Collector

STATION = "sides"
NEWEST_FIRST = [(f"{STATION}-{c:06d}", c) for c in range(17, 0, -1)]  # cycles 17 .. 1


class Queued:
    def __init__(self) -> None:
        self.keys: list[str] = []

    def submit(self, sample) -> bool:
        self.keys.append(sample.key)
        return True


def collector(missing: set[str]) -> tuple[Collector, Queued, list[str]]:
    """A collector on a station holding NEWEST_FIRST, the database holding all but `missing`;
    history pages of 10. Also the selectors it asked."""
    queued, asked = Queued(), []
    c = Collector(None, queued, lambda: None, backfill_page=10)  # type: ignore[arg-type]

    def history(selector: str) -> list[tuple[str, bytes]]:
        asked.append(selector)
        ids = [rid for rid, _ in NEWEST_FIRST]
        start = ids.index(selector.split("before=")[1]) + 1 if "before=" in selector else 0
        page = NEWEST_FIRST[start : start + 10]
        return [
            (keys.history_results_reply(STATION, "B", rid), json.dumps({"cycle": cyc}).encode())
            for rid, cyc in page
        ]

    c._history = history  # type: ignore[method-assign]
    c._known = lambda ids: set(ids) - missing  # type: ignore[method-assign]
    return c, queued, asked


@pytest.mark.parametrize(("through", "pages", "found"), [(None, 1, False), (2, 2, True)])
def test_a_backfill_pages_on_to_the_cycle_it_was_asked_for(through, pages, found):
    lost = f"{STATION}-000002"
    c, queued, asked = collector({lost})
    try:
        n = c._backfill_results(STATION, through)
    finally:
        c._queries.shutdown()
    assert len(asked) == pages  # the newest page holds nothing new: it stops there, or not
    assert (n == 1) is found
    assert any(k.endswith("/" + lost) for k in queued.keys) is found
