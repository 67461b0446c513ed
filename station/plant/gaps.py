"""Which stations skipped a cycle: results missed on the bus, told from the cycle numbers.

A station numbers its cycles 1, 2, 3, ... (`cycle` of a result). A result put with Zenoh's
default congestion control is dropped where a router's queue is full, and nothing tells the
subscriber; a cycle number that jumps does. `CycleGaps` is fed the results of each committed
transaction of the collector's writers, tagged with the order in which the writers took their
batches (a batch taken earlier may still be in another writer's hands and hold the missing
cycle), and names the stations whose missing cycles no earlier batch can bring any more, each
with the oldest such cycle: the collector backfills those from their history, that far back. A
station's first result seen, a cycle that goes down by more than `MAX_TRACKED` (a new store;
a smaller drop cannot be told from late or repeated cycles, so a new store's gaps below the old
store's newest cycle are not flagged) and a cycle that ends without a result (aborted) are not
errors; the last costs a backfill down to it. Pure and not thread-safe: the writer calls it
under its lock.
"""

from __future__ import annotations

from collections.abc import Iterable

MAX_TRACKED = 1000  # a jump of more cycles than this flags the station at once


class CycleGaps:
    """Missing cycles per station (see the module docstring)."""

    def __init__(self) -> None:
        self._newest: dict[str, int] = {}
        self._missing: dict[str, dict[int, int]] = {}  # station -> cycle -> take it was seen at
        self._in_flight: set[int] = set()
        self._now: dict[str, int] = {}  # flagged by a jump too long to track: its first cycle
        self._taken = 0

    def take(self) -> int:
        """A writer took a batch: its take number (commit it with `committed`)."""
        self._taken += 1
        self._in_flight.add(self._taken)
        return self._taken

    def committed(self, take: int, results: Iterable[tuple[str, int]]) -> dict[str, int]:
        """The batch `take` was written with these (station, cycle); the stations with a cycle
        missing that no batch still in flight was taken before, and the oldest such cycle."""
        self._in_flight.discard(take)
        for station, cycle in results:
            newest = self._newest.get(station)
            missing = self._missing.setdefault(station, {})
            if newest is None or cycle < newest - MAX_TRACKED:
                self._newest[station] = cycle  # first seen, or a new cycle counter
            elif cycle > newest + 1 + MAX_TRACKED:
                self._newest[station] = cycle
                self._now[station] = min(self._now.get(station, newest + 1), newest + 1)
            elif cycle > newest:
                missing.update(dict.fromkeys(range(newest + 1, cycle), take))
                self._newest[station] = cycle
            else:
                missing.pop(cycle, None)
        oldest = min(self._in_flight, default=self._taken + 1)
        flagged = dict(self._now)
        self._now.clear()
        for station, missing in self._missing.items():
            settled = [c for c, seen in missing.items() if seen < oldest]
            for c in settled:
                del missing[c]
            if settled:
                flagged[station] = min(flagged.get(station, settled[0]), *settled)
        return dict(sorted(flagged.items()))
