"""The plant collector on Zenoh: subscriptions, backfill, plant queries.

- Subscribes to `station/*/results/**` and `station/*/calibration/**`; every sample goes to
  the writer's queue as it arrives (nothing else happens on the Zenoh thread).
- Backfill: a station is backfilled from its history queryables (`station/<id>/history/
  results/**`, paged back from the newest, and `.../history/calibration/**`) when its liveliness
  token `station/<id>/alive` appears — at start for every station already alive (a
  liveliness subscriber with history), and again whenever a station comes back after a link
  or process went down — and when the writer had to drop one of its samples (queue full).
  The results are asked for a page at a time (`?limit=<page>;before=<oldest of the last
  page>`); the ones not yet in PostgreSQL are queued, and paging stops at the first page that
  holds no new result or is not full, so an outage of any length is filled in. A backfill
  asked for because the station's cycle numbers skipped (the writer's `on_gap` with a cycle)
  also pages on until it has reached that cycle. The replies go
  through the same queue; `on conflict do nothing` keeps what was stored once.
- Answers `plant/history/**` (docs/plant.md) from its own read connection, off the Zenoh
  thread.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from datetime import datetime
from typing import Any

import psycopg
import zenoh
from pydantic import BaseModel, ValidationError

from station.api.keys import HISTORY_LIMIT_DEFAULT, HISTORY_LIMIT_MAX
from station.plant import keys
from station.plant.db import PlantDb, utc_now
from station.plant.writer import Sample, Writer, deepest

log = logging.getLogger(__name__)
MAX_LIMIT = 1000


class _Cycle(BaseModel):
    cycle: int  # of a history reply, to know how far back a page reaches


def _cycle_of(payload: bytes) -> int | None:
    try:
        return _Cycle.model_validate_json(payload).cycle
    except ValidationError:  # the writer quarantines it with the reason
        return None


def _dumps(payload: dict[str, Any]) -> str:
    return json.dumps({"schema": 1, **payload}, allow_nan=False, default=str)


class Collector:
    """Zenoh side of the plant collector (see the module docstring)."""

    def __init__(
        self,
        session: zenoh.Session,
        writer: Writer,
        read_db: Callable[[], PlantDb],
        backfill_timeout_s: float = 10.0,
        reconcile_s: float = 0.0,
        backfill_page: int = HISTORY_LIMIT_DEFAULT,
    ) -> None:
        if not 1 <= backfill_page <= HISTORY_LIMIT_MAX:
            raise ValueError(f"backfill_page: 1..{HISTORY_LIMIT_MAX}, got {backfill_page}")
        self.session = session
        self.writer = writer
        self.read_db = read_db
        self.backfill_timeout_s = backfill_timeout_s
        self.reconcile_s = reconcile_s
        self.backfill_page = backfill_page
        self.alive: set[str] = set()
        self.backfills = 0
        self._entities: list[Any] = []
        self._wanted: queue.Queue[str | None] = queue.Queue()
        self._pending: dict[str, int | None] = {}  # station -> the cycle to reach, if any
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._backfiller = threading.Thread(target=self._backfill_loop, name="plant-backfill")
        self._queries = ThreadPoolExecutor(1, thread_name_prefix="plant-query")
        self._db: PlantDb | None = None  # the query thread's connection
        self._backfill_db: PlantDb | None = None  # the backfill thread's

    # --- lifecycle --------------------------------------------------------------------------

    def start(self) -> None:
        self.writer.on_gap = self.request_backfill
        self._backfiller.start()
        for key in (keys.RESULTS_ALL, keys.CALIBRATION_ALL):
            self._entities.append(self.session.declare_subscriber(key, self._on_sample))
        self._entities.append(
            self.session.declare_queryable(keys.PLANT_HISTORY, self._on_query, complete=True)
        )
        self._entities.append(
            self.session.liveliness().declare_subscriber(
                keys.ALIVE_ALL, self._on_alive, history=True
            )
        )
        if self.reconcile_s > 0:
            threading.Thread(
                target=self._reconcile_loop, name="plant-reconcile", daemon=True
            ).start()

    def close(self) -> None:
        self._stop.set()
        for entity in self._entities:
            try:
                entity.undeclare()
            except Exception:  # the session may be closing already
                log.debug("undeclare failed", exc_info=True)
        self._wanted.put(None)
        self._backfiller.join(self.backfill_timeout_s + 5)
        self._queries.shutdown(wait=True, cancel_futures=True)
        for db in (self._db, self._backfill_db):
            if db is not None:
                db.close()

    # --- live samples (Zenoh threads) -------------------------------------------------------

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        self.writer.submit(
            Sample(str(sample.key_expr), sample.payload.to_bytes(), "live", utc_now())
        )

    def _on_alive(self, sample: zenoh.Sample) -> None:
        station = keys.station_of(str(sample.key_expr))
        if station is None:
            return
        if sample.kind == zenoh.SampleKind.PUT:
            with self._lock:
                self.alive.add(station)
            log.info("station %s alive: backfilling", station)
            self.request_backfill(station)
        else:
            with self._lock:
                self.alive.discard(station)
            log.info("station %s gone", station)

    # --- backfill ---------------------------------------------------------------------------

    def request_backfill(self, station: str, through_cycle: int | None = None) -> None:
        """Queue a backfill of `station` (once, however often it is asked while pending),
        paging back at least to `through_cycle` if given."""
        with self._lock:
            if station in self._pending:
                self._pending[station] = deepest(self._pending[station], through_cycle)
                return
            self._pending[station] = through_cycle
        self._wanted.put(station)

    def _backfill_loop(self) -> None:
        while True:
            station = self._wanted.get()
            if station is None or self._stop.is_set():
                return
            with self._lock:
                through_cycle = self._pending.pop(station, None)
            try:
                n = self.backfill(station, through_cycle)
                log.info("station %s: %d history records queued", station, n)
            except Exception:  # a station that does not answer must not stop the others
                log.exception("backfill of %s failed", station)

    def backfill(self, station: str, through_cycle: int | None = None) -> int:
        """Query the station's history; the records to store are queued as 'backfill'
        samples. Returns how many were queued."""
        n = self._backfill_results(station, through_cycle)
        for reply in self._history(keys.history_calibration(station)):
            self.writer.submit(Sample(*reply, "backfill", utc_now()))
            n += 1
        self.backfills += 1
        return n

    def _backfill_results(self, station: str, through_cycle: int | None) -> int:
        """Page back through the station's results until a page brings nothing new (and
        reaches `through_cycle`, if given) or is the last; queue the results PostgreSQL does
        not hold."""
        n, before = 0, None
        while not self._stop.is_set():
            page = self._history(keys.history_results_page(station, self.backfill_page, before))
            ids = [key.rsplit("/", 1)[1] for key, _ in page]
            known = self._known(ids)
            for key, payload in page:
                if known is None or key.rsplit("/", 1)[1] not in known:
                    self.writer.submit(Sample(key, payload, "backfill", utc_now()))
                    n += 1
            if known is None or len(page) < self.backfill_page:
                break
            cycles = [c for c in (_cycle_of(p) for _, p in page) if c is not None]
            reached = through_cycle is None or not cycles or min(cycles) <= through_cycle
            if reached and not set(ids) - known:
                break
            before = ids[-1]  # replies come newest first: page back from the oldest
        return n

    def _known(self, result_ids: list[str]) -> set[str] | None:
        """The ids already stored; None if the database cannot say (then this page is queued
        whole, the writer's `on conflict` keeps each result once, and paging stops there: the
        next backfill of the station goes further)."""
        if not result_ids:
            return set()
        try:
            if self._backfill_db is None:
                self._backfill_db = self.read_db()
            return self._backfill_db.known_results(result_ids)
        except psycopg.Error as exc:
            log.warning("backfill: stored ids unknown (%s); queueing this page only", exc)
            if self._backfill_db is not None:
                self._backfill_db.close()
                self._backfill_db = None
            return None

    def _history(self, selector: str) -> list[tuple[str, bytes]]:
        """(key, payload) of every record reply, in the order the station sent them (no
        consolidation: the default one may hold replies back and hand them on in any order);
        error replies logged."""
        out = []
        replies = self.session.get(
            selector, timeout=self.backfill_timeout_s, consolidation=zenoh.ConsolidationMode.NONE
        )
        for reply in replies:
            if reply.ok is None:
                log.warning("%s: error reply %s", selector, reply.err.payload.to_string())  # type: ignore[union-attr]  # zenoh: err set when ok is None
                continue
            out.append((str(reply.ok.key_expr), reply.ok.payload.to_bytes()))
        return out

    def _reconcile_loop(self) -> None:
        while not self._stop.wait(self.reconcile_s):
            with self._lock:
                alive = sorted(self.alive)
            for station in alive:
                self.request_backfill(station)

    # --- plant queries ----------------------------------------------------------------------

    def _on_query(self, query: zenoh.Query) -> None:
        self._queries.submit(self._answer, query)

    def _answer(self, query: zenoh.Query) -> None:
        """Reply, then finalise the query (`with query`), whatever happens."""
        with query:
            self._answer_in(query)

    def _answer_in(self, query: zenoh.Query) -> None:
        selector = str(query.key_expr)
        try:
            if self._db is None:
                self._db = self.read_db()
            for key, payload in self._replies(selector, query.parameters):
                try:
                    query.reply(key, _dumps(payload), encoding=zenoh.Encoding.APPLICATION_JSON)
                except zenoh.ZError:  # a key the querier's selector does not take
                    continue
        except ValueError as exc:
            query.reply_err(_dumps({"ok": False, "error": f"{selector}: {exc}"}))
        except Exception as exc:
            log.exception("plant query %s failed", selector)
            if self._db is not None:
                self._db.close()
                self._db = None
            query.reply_err(_dumps({"ok": False, "error": f"{selector}: internal error: {exc}"}))

    def _replies(self, selector: str, parameters: Any) -> list[tuple[str, dict[str, Any]]]:
        """The (key, payload) replies to one plant query (see docs/plant.md)."""
        assert self._db is not None
        if not selector.startswith(keys.PLANT_HISTORY_PREFIX):
            raise ValueError(f"plant queries are on {keys.PLANT_HISTORY}")
        chunks = selector[len(keys.PLANT_HISTORY_PREFIX) :].split("/")
        wanted = zenoh.KeyExpr(selector)

        def literal(i: int) -> str | None:
            c = chunks[i] if i < len(chunks) else "**"
            return None if "*" in c or "$" in c else c

        kind = literal(0)
        limit = _limit(parameters)
        out: list[tuple[str, dict[str, Any]]] = []
        if kind in (None, "results"):
            since = _since(parameters)
            rows = self._db.results(literal(1), literal(2), literal(3), since, limit)
            out += [(keys.plant_result(s, b, r), p) for s, b, r, p in rows]
        if kind in (None, "stations"):
            out += [(keys.plant_station(s["station"]), s) for s in self._db.stations()]
        if kind in (None, "deviations"):
            devs = self._db.deviations(literal(1), literal(2))
            out += [(keys.plant_deviation(r["station_id"], r["feature"]), r) for r in devs]
        if kind not in (None, "results", "stations", "deviations"):
            raise ValueError(
                f"unknown plant history {kind!r}: plant/history/results/<station>/<body_id>/"
                "<result_id>, plant/history/stations/<station>, plant/history/deviations/"
                "<station>/<feature>"
            )
        return [(k, p) for k, p in out if wanted.intersects(zenoh.KeyExpr(k))]


def _limit(parameters: Any) -> int:
    text = parameters.get("limit") if parameters is not None else None
    if text is None:
        return 100
    if not text.isdigit() or not 1 <= int(text) <= MAX_LIMIT:
        raise ValueError(f"parameter limit: an integer 1..{MAX_LIMIT}, got {text!r}")
    return int(text)


def _since(parameters: Any) -> datetime | None:
    text = parameters.get("since") if parameters is not None else None
    if text is None:
        return None
    try:
        t = datetime.fromisoformat(text)
    except ValueError:
        raise ValueError(f"parameter since: an ISO 8601 time, got {text!r}") from None
    if t.tzinfo is None:
        raise ValueError(f"parameter since: give the time zone (…Z or +00:00), got {text!r}")
    return t
