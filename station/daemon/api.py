"""The daemon's Zenoh interface (docs/zenoh-api.md): command queryables, publications, history.

Zenoh calls the callbacks on its own threads. Commands that act are handed to the event loop
(`run_coroutine_threadsafe`); their handlers run and reply there. `status` only reads: it is
answered on the Zenoh thread from the daemon's snapshot (`StatusView`), which skips the hop to
the loop. Every payload is JSON with `"schema": 1`; a bad payload is an error reply, never an
exception in the daemon.
"""

from __future__ import annotations

import asyncio
import json
import logging
from collections.abc import Awaitable, Callable
from typing import Any, Literal

import zenoh
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from station.config import describe_error, dotted_path

log = logging.getLogger(__name__)

SCHEMA = 1
MAX_PAYLOAD_BYTES = 65536
BODY_ID_PATTERN = r"^[A-Za-z0-9_-]{1,64}$"


class Command(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class MeasureCommand(Command):
    body_id: str | None = Field(default=None, pattern=BODY_ID_PATTERN)


class CalibrateCommand(Command):
    method: Literal["posture", "kinematic", "kinematic_compensated"]
    robots: list[str] = Field(min_length=1)


class AckCommand(Command):
    run_id: str
    seq: int = Field(ge=1)
    note: str = ""


class ActivateCommand(Command):
    robot: str
    calibration_id: int = Field(ge=1)
    reason: str = Field(min_length=1, max_length=500)


class EmptyCommand(Command):
    pass


COMMANDS: dict[str, type[Command]] = {
    "measure": MeasureCommand,
    "calibrate": CalibrateCommand,
    "abort": EmptyCommand,
    "ack": AckCommand,
    "activate": ActivateCommand,
    "status": EmptyCommand,
}

Handler = Callable[[str, Command], Awaitable[dict[str, Any]]]
HistoryHandler = Callable[[str], list[tuple[str, dict[str, Any]]]]
StatusView = Callable[[], dict[str, Any]]  # safe to call on any thread


def parse_command(name: str, payload: bytes | None) -> Command:
    """Validate a command payload; raises ValueError with a message naming the field."""
    raw = payload or b""
    if len(raw) > MAX_PAYLOAD_BYTES:
        raise ValueError(f"payload of {len(raw)} bytes is over the limit of {MAX_PAYLOAD_BYTES}")
    text = raw.decode("utf-8", errors="strict").strip() if raw else ""
    try:
        data = json.loads(text) if text else {}
    except json.JSONDecodeError as exc:
        raise ValueError(f"payload is not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"payload must be a JSON object, got {type(data).__name__}")
    schema = data.pop("schema", SCHEMA)
    if schema != SCHEMA or isinstance(schema, bool):
        raise ValueError(f"payload.schema: this daemon speaks schema {SCHEMA}, got {schema!r}")
    try:
        return COMMANDS[name].model_validate(data)
    except ValidationError as exc:
        problems = [f"payload.{dotted_path(e['loc'])}: {describe_error(e)}" for e in exc.errors()]
        raise ValueError("; ".join(problems)) from None


def dumps(payload: dict[str, Any]) -> str:
    return json.dumps({"schema": SCHEMA, **payload}, allow_nan=False)


class StationApi:
    """Declares the station's Zenoh entities and routes queries to the daemon's handlers."""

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
        self.prefix = f"station/{station_id}"
        self.loop = loop
        self.handler = handler
        self.history = history
        self.status = status
        self._entities: list[Any] = []
        self._publishers: dict[str, zenoh.Publisher] = {}

    def declare(self) -> None:
        for name in COMMANDS:
            key = f"{self.prefix}/cmd/{name}"
            self._entities.append(
                self.session.declare_queryable(
                    key, lambda q, name=name: self._on_query(name, q), complete=True
                )
            )
        for kind in self.history:
            key = f"{self.prefix}/history/{kind}/**"
            self._entities.append(
                self.session.declare_queryable(
                    key, lambda q, kind=kind: self._on_history(kind, q), complete=True
                )
            )
        for topic in ("state", "progress", "prompt"):
            self._publishers[topic] = self.session.declare_publisher(
                f"{self.prefix}/{topic}", encoding=zenoh.Encoding.APPLICATION_JSON
            )
        self._entities.append(self.session.liveliness().declare_token(f"{self.prefix}/alive"))

    def close(self) -> None:
        for entity in [*self._entities, *self._publishers.values()]:
            try:
                entity.undeclare()
            except Exception:  # undeclaring on shutdown; the session closes next
                log.debug("undeclare failed", exc_info=True)
        self._entities.clear()
        self._publishers.clear()

    # --- publications (call from the event loop) ---------------------------------------------

    def publish(self, topic: str, payload: dict[str, Any]) -> None:
        """Publish on state/progress/prompt."""
        self._publishers[topic].put(dumps(payload))

    def put(self, suffix: str, payload: dict[str, Any]) -> None:
        """Publish on `station/<id>/<suffix>` (results/<body_id>, calibration/<robot>)."""
        self.session.put(
            f"{self.prefix}/{suffix}", dumps(payload), encoding=zenoh.Encoding.APPLICATION_JSON
        )

    # --- queries (Zenoh threads -> loop) --------------------------------------------------------

    def _on_query(self, name: str, query: zenoh.Query) -> None:
        payload = query.payload.to_bytes() if query.payload is not None else None
        if name == "status":
            self._reply(name, query, self._status_reply(payload))
            return
        key, selector = f"{self.prefix}/cmd/{name}", str(query.key_expr)
        if selector != key:  # a wildcard get (a key browser) must not start or abort anything
            error = f"{name}: a command takes its exact key {key}; {selector} was not carried out"
            self._reply(name, query, {"ok": False, "error": error})
            return
        asyncio.run_coroutine_threadsafe(self._answer(name, query, payload), self.loop)

    def _status_reply(self, payload: bytes | None) -> dict[str, Any]:
        try:
            parse_command("status", payload)
            return {"ok": True, **self.status()}
        except (ValueError, UnicodeDecodeError) as exc:
            return {"ok": False, "error": f"status: {exc}"}
        except Exception as exc:  # a bug must not kill the Zenoh thread
            log.exception("status failed")
            return {"ok": False, "error": f"status: internal error: {exc}"}

    async def _answer(self, name: str, query: zenoh.Query, payload: bytes | None) -> None:
        try:
            command = parse_command(name, payload)
            reply = {"ok": True, **await self.handler(name, command)}
        except (ValueError, UnicodeDecodeError) as exc:
            reply = {"ok": False, "error": f"{name}: {exc}"}
        except Exception as exc:  # a handler bug must not kill the daemon
            log.exception("command %s failed", name)
            reply = {"ok": False, "error": f"{name}: internal error: {exc}"}
        self._reply(name, query, reply)

    def _reply(self, name: str, query: zenoh.Query, reply: dict[str, Any]) -> None:
        key = f"{self.prefix}/cmd/{name}"
        try:
            query.reply(key, dumps(reply), encoding=zenoh.Encoding.APPLICATION_JSON)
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
        base = f"{self.prefix}/history/{kind}/"
        rest = selector[len(base) :] if selector.startswith(base) else "**"
        try:
            wanted = zenoh.KeyExpr(selector)
            rows = self.history[kind](rest)
            replied = 0
            for key_suffix, payload in rows:
                key = base + key_suffix
                if not (wanted.intersects(zenoh.KeyExpr(key)) or key.startswith(selector + "/")):
                    continue
                try:
                    query.reply(key, dumps(payload), encoding=zenoh.Encoding.APPLICATION_JSON)
                except zenoh.ZError:  # below the selector, and the querier takes matching keys only
                    continue
                replied += 1
            if rows and not replied:
                shape = "<body_id>/<result_id>" if kind == "results" else "<robot>/<cal_id>"
                error = (
                    f"history: no record key matches {selector}; records are on {base}{shape} "
                    f"(list them with {base}**)"
                )
                query.reply_err(
                    dumps({"ok": False, "error": error}), encoding=zenoh.Encoding.APPLICATION_JSON
                )
        except Exception:
            log.exception("history query %s failed", selector)
