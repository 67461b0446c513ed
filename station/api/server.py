"""`StationApi`: the queryables, publishers and liveliness token a station declares.

Zenoh calls the callbacks on its own threads. Commands that act are handed to the event loop
(`run_coroutine_threadsafe`); their handler runs and replies there. `status` only reads: it is
answered on the Zenoh thread from the daemon's snapshot (`StatusView`), without the hop to the
loop. A bad payload is an error reply, never an exception in the daemon.

With `STATIOND_LOOP_LATENCY_LOG` set to a file path (benches), every command answered on the
loop appends one line `<epoch s> <command> <ms>`: the time from its Zenoh callback to its
handler starting on the loop (the loop's latency).
"""

from __future__ import annotations

import asyncio
import functools
import logging
import os
import time
from collections.abc import Awaitable, Callable
from typing import Any

import zenoh
from pydantic import BaseModel

from station.api.codec import as_dict, dumps, parse_command
from station.api.keys import COMMANDS, HISTORY_SHAPES, StationKeys
from station.api.models import Command
from station.zenoh_session import selector_parameters

log = logging.getLogger(__name__)

Handler = Callable[[str, Command], Awaitable[BaseModel]]
# (rest of the key below history/<kind>/, the selector's parameters) -> (key suffix, payload);
# a bad parameter is a ValueError, answered as an error reply
HistoryHandler = Callable[[str, dict[str, str]], list[tuple[str, dict[str, Any]]]]
StatusView = Callable[[], BaseModel | dict[str, Any]]  # safe to call on any thread
JSON = zenoh.Encoding.APPLICATION_JSON
LATENCY_LOG_ENV = "STATIOND_LOOP_LATENCY_LOG"


class StationApi:
    """Declares a station's Zenoh entities and routes queries to its handlers."""

    def __init__(
        self,
        session: zenoh.Session,
        station_id: str,
        loop: asyncio.AbstractEventLoop,
        handler: Handler,
        history: dict[str, HistoryHandler],
        status: StatusView,
    ) -> None:
        self.session = session
        self.keys = StationKeys(station_id)
        self.loop = loop
        self.handler = handler
        self.history = history
        self.status = status
        self._entities: list[Any] = []
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._status_cache: tuple[Any, str] | None = None  # (snapshot, its reply's JSON)
        latency_log = os.environ.get(LATENCY_LOG_ENV)
        self._latency_log = open(latency_log, "a", buffering=1) if latency_log else None  # noqa: SIM115

    def declare(self) -> None:
        for name in COMMANDS:
            self._entities.append(
                self.session.declare_queryable(
                    self.keys.command(name),
                    functools.partial(self._on_query, name),
                    complete=True,
                )
            )
        for kind in self.history:
            self._entities.append(
                self.session.declare_queryable(
                    self.keys.history(kind),
                    functools.partial(self._on_history, kind),
                    complete=True,
                )
            )
        for key in (self.keys.state, self.keys.progress, self.keys.prompt):
            self._publishers[key] = self.session.declare_publisher(key, encoding=JSON)
        self._entities.append(self.session.liveliness().declare_token(self.keys.alive))

    def close(self) -> None:
        for entity in [*self._entities, *self._publishers.values()]:
            try:
                entity.undeclare()
            except Exception:  # undeclaring on shutdown; the session closes next
                log.debug("undeclare failed", exc_info=True)
        self._entities.clear()
        self._publishers.clear()
        if self._latency_log is not None:
            self._latency_log.close()

    # --- publications (call from the event loop) ---------------------------------------------

    def linked(self) -> bool:
        """The session reaches a router or a peer (a put made otherwise is dropped silently)."""
        info = self.session.info
        return bool(info.routers_zid()) or bool(info.peers_zid())

    def publish(self, key: str, payload: BaseModel | dict[str, Any]) -> None:
        """Publish on a key of `self.keys`: state/progress/prompt through their publishers,
        results/<body_id> and calibration/<robot> with a put."""
        publisher = self._publishers.get(key)
        if publisher is not None:
            publisher.put(dumps(payload))
        else:
            self.session.put(key, dumps(payload), encoding=JSON)

    # --- queries (Zenoh threads -> loop) --------------------------------------------------------

    def _on_query(self, name: str, query: zenoh.Query) -> None:
        payload = query.payload.to_bytes() if query.payload is not None else None
        if name == "status":
            self._reply(name, query, self._status_reply(payload))
            return
        key, selector = self.keys.command(name), str(query.key_expr)
        if selector != key:  # a wildcard get (a key browser) must not start or abort anything
            error = f"{name}: a command takes its exact key {key}; {selector} was not carried out"
            self._reply(name, query, {"ok": False, "error": error})
            return
        arrived = time.perf_counter()
        asyncio.run_coroutine_threadsafe(self._answer(name, query, payload, arrived), self.loop)

    def _status_reply(self, payload: bytes | None) -> dict[str, Any] | str:
        """The status reply, encoded once per snapshot (the snapshot is a new object whenever
        it changes); an empty payload needs no parsing."""
        try:
            if payload not in (None, b"", b"{}"):
                parse_command("status", payload)
            view = self.status()
            cached = self._status_cache
            if cached is None or cached[0] is not view:
                cached = self._status_cache = (view, dumps({"ok": True, **as_dict(view)}))
            return cached[1]
        except (ValueError, UnicodeDecodeError) as exc:
            return {"ok": False, "error": f"status: {exc}"}
        except Exception as exc:  # a bug must not kill the Zenoh thread
            log.exception("status failed")
            return {"ok": False, "error": f"status: internal error: {exc}"}

    async def _answer(
        self, name: str, query: zenoh.Query, payload: bytes | None, arrived: float
    ) -> None:
        if self._latency_log is not None:
            wait_ms = 1e3 * (time.perf_counter() - arrived)
            self._latency_log.write(f"{time.time():.6f} {name} {wait_ms:.3f}\n")
        try:
            command = parse_command(name, payload)
            reply = {"ok": True, **as_dict(await self.handler(name, command))}
        except (ValueError, UnicodeDecodeError) as exc:
            reply = {"ok": False, "error": f"{name}: {exc}"}
        except Exception as exc:  # a handler bug must not kill the daemon
            log.exception("command %s failed", name)
            reply = {"ok": False, "error": f"{name}: internal error: {exc}"}
        self._reply(name, query, reply)

    def _reply(self, name: str, query: zenoh.Query, reply: dict[str, Any] | str) -> None:
        """`reply`: the reply's fields, or its JSON text already encoded."""
        key = self.keys.command(name)
        try:
            query.reply(key, reply if isinstance(reply, str) else dumps(reply), encoding=JSON)
        except Exception:  # the querier may have gone (timeout)
            log.warning("reply to %s could not be sent", key, exc_info=True)

    def _on_history(self, kind: str, query: zenoh.Query) -> None:
        selector = str(query.key_expr)
        self.loop.call_soon_threadsafe(self._answer_history, kind, query, selector)

    def _answer_history(self, kind: str, query: zenoh.Query, selector: str) -> None:
        """One reply per record whose key the selector matches (an exact record key included),
        or that lies below it (`…/results/<body_id>`: for a querier that accepts replies on any
        key, as stationctl does); records but none the querier takes: one error reply saying
        how the keys are built."""
        base = self.keys.history(kind, "")
        rest = selector[len(base) + 1 :] if selector.startswith(base + "/") else "**"
        try:
            wanted = zenoh.KeyExpr(selector)
            rows = self.history[kind](rest, selector_parameters(query))
            replied = 0
            for key_suffix, payload in rows:
                key = self.keys.history(kind, key_suffix)
                if not (wanted.intersects(zenoh.KeyExpr(key)) or key.startswith(selector + "/")):
                    continue
                try:
                    query.reply(key, dumps(payload), encoding=JSON)
                except zenoh.ZError:  # below the selector, and the querier takes matching keys only
                    continue
                replied += 1
            if rows and not replied:
                shape = HISTORY_SHAPES[kind]
                error = (
                    f"history: no record key matches {selector}; records are on {base}/{shape} "
                    f"(list them with {self.keys.history(kind)})"
                )
                query.reply_err(dumps({"ok": False, "error": error}), encoding=JSON)
        except ValueError as exc:
            query.reply_err(dumps({"ok": False, "error": str(exc)}), encoding=JSON)
        except Exception:
            log.exception("history query %s failed", selector)
