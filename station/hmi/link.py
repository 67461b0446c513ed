"""The HMI's Zenoh client: one session to one station, the live picture of it, and commands.

Publications (`station/<id>/**`, one subscriber so they stay in order) update `picture`, and
each becomes an event `{"type", "data", "t_hmi"}` handed to every listener (the SSE streams)
on the asyncio loop. Device health and the active calibrations come from `cmd/status`, asked
every `status_period_s`; an event goes out only when they change. Payloads are the JSON of
docs/zenoh-api.md; keys come from `station.hmi.keys`.
"""

from __future__ import annotations

import asyncio
import json
import logging
import threading
from collections.abc import Callable, Sequence
from typing import Any, cast

import zenoh

from station.clock import utc_now
from station.hmi import keys
from station.zenoh_session import find_credentials, session_config

log = logging.getLogger(__name__)

Listener = Callable[[dict[str, Any]], None]
MAX_ALARMS = 50
MAX_CAL_EVENTS = 20
HEALTH_KEYS = (  # what of a device's health the page shows (not the ever-changing last_ok)
    "connected",
    "reconnects",
    "timeouts",
    "framing_errors",
    "checksum_errors",
    "device_errors",
    "protocol_errors",
    "stale_data",
    "last_error",
)


def zenoh_config(
    connect: Sequence[str], config_file: str | None, credentials_file: str | None
) -> zenoh.Config:
    """A client config (multicast scouting off) as the HMI's principal: credentials from
    `credentials_file` or the environment, as every client of the project takes them
    (`station.zenoh_session.find_credentials`, docs/security.md)."""
    creds = find_credentials(credentials_file)
    return session_config("client", connect=connect, config_file=config_file, credentials=creds)


def _load(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return None


def _plan(result: dict[str, Any]) -> dict[str, list[str]]:
    """Feature names per robot, in order, from a result (the next cycle measures the same)."""
    plan: dict[str, list[str]] = {}
    for f in result.get("features", []):
        plan.setdefault(str(f.get("robot")), []).append(str(f.get("name")))
    return plan


class StationLink:
    """The Zenoh session of the HMI and what it knows of the station."""

    def __init__(
        self,
        station: str,
        conf: zenoh.Config,
        reply_timeout_s: float = 5.0,
        status_period_s: float = 0.5,
    ) -> None:
        self.station = station
        self.reply_timeout_s = reply_timeout_s
        self.status_period_s = status_period_s
        self.session = zenoh.open(conf)
        self._lock = threading.Lock()
        self._listeners: set[Listener] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop = threading.Event()
        self.picture: dict[str, Any] = {
            "station": station,
            "state": None,
            "reason": "",
            "state_t": None,
            "prompt": None,
            "cycle": None,
            "calibration_events": [],
            "result": None,
            "plan": {},
            "devices": {},
            "devices_t": None,
            "calibrations": {},
            "sensor_calibrations": {},
            "warnings": [],
            "drift": {},
            "alarms": [],
            "link": "connecting",
        }
        self._sub: Any = None
        self._poller = threading.Thread(target=self._poll_status, name="hmi-status", daemon=True)

    def start(self, loop: asyncio.AbstractEventLoop) -> None:
        """Subscribe, read the newest stored result, and start the status poller."""
        self._loop = loop
        self._sub = self.session.declare_subscriber(keys.everything(self.station), self._on_sample)
        self._load_latest_result()
        self._poller.start()

    def close(self) -> None:
        self._stop.set()
        if self._poller.is_alive():
            self._poller.join(self.reply_timeout_s + 1)
        if self._sub is not None:
            self._sub.undeclare()
        self.session.close()

    # listeners (called on the asyncio loop)
    def add_listener(self, listener: Listener) -> dict[str, Any]:
        """Register a listener; returns the current picture (a copy) to start from."""
        with self._lock:
            self._listeners.add(listener)
            return cast(dict[str, Any], json.loads(json.dumps(self.picture)))

    def remove_listener(self, listener: Listener) -> None:
        with self._lock:
            self._listeners.discard(listener)

    def _emit(self, kind: str, data: Any) -> None:
        event = {"type": kind, "data": data, "t_hmi": utc_now()}
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        with self._lock:
            listeners = list(self._listeners)
        for listener in listeners:
            loop.call_soon_threadsafe(listener, event)

    # publications (Zenoh thread)
    def _on_sample(self, sample: zenoh.Sample) -> None:
        sfx = keys.suffix(self.station, str(sample.key_expr))
        kind = keys.publication_kind(sfx)
        if kind is None:
            return
        data = _load(sample.payload.to_string())
        if not isinstance(data, dict):
            log.warning("%s: payload is not a JSON object", sample.key_expr)
            return
        with self._lock:
            self._apply(kind, sfx, data)
        self._emit(kind, data if kind != "alarm" else {"key": sfx, **data})

    def _apply(self, kind: str, sfx: str, data: dict[str, Any]) -> None:
        p = self.picture
        if kind == "state":
            p["state"], p["reason"] = data.get("state"), data.get("reason")
            p["state_t"] = data.get("t")
            if p["state"] != "calibrating":
                p["prompt"] = None
        elif kind == "prompt":
            p["prompt"] = data
        elif kind == "progress" and data.get("kind") == "feature":
            cycle = p["cycle"]
            if cycle is None or cycle.get("cycle") != data.get("cycle"):
                cycle = p["cycle"] = {
                    "cycle": data.get("cycle"),
                    "body_id": data.get("body_id"),
                    "features": [],
                }
            cycle["done"], cycle["total"] = data.get("done"), data.get("total")
            feature = data.get("feature") or {}
            cycle["features"].append(
                {k: feature.get(k) for k in ("name", "robot", "status", "kind")}
            )
        elif kind == "progress" and data.get("kind") == "calibration":
            events = p["calibration_events"]
            events.append(data)
            del events[:-MAX_CAL_EVENTS]
        elif kind == "result":
            p["result"], p["plan"] = data, _plan(data)
        elif kind == "calibration" and "robot" in data:
            p["calibrations"][data["robot"]] = data.get("calibration")
            p["sensor_calibrations"][data["robot"]] = data.get("sensor_calibration")
        elif kind == "alarm":
            p["alarms"].append({"key": sfx, **data})
            del p["alarms"][:-MAX_ALARMS]

    # status and history (poller thread)
    def _poll_status(self) -> None:
        while not self._stop.wait(self.status_period_s):
            reply = self.command_sync("status", {})
            with self._lock:
                if not reply["ok"]:
                    changed = self.picture["link"] != reply["error"]
                    self.picture["link"] = reply["error"]
                    status = None
                else:
                    status = reply["reply"]
                    changed = self.picture["link"] != "ok"
                    self.picture["link"] = "ok"
            if changed:
                self._emit("link", self.picture["link"])
            if status is not None:
                self._merge_status(status)

    def _merge_status(self, status: dict[str, Any]) -> None:
        devices = {
            name: {k: h.get(k) for k in HEALTH_KEYS}
            for name, h in (status.get("devices") or {}).items()
        }
        calibrations = status.get("calibrations") or {}
        sensor = status.get("sensor_calibrations") or {}
        warnings = status.get("warnings") or []
        drift = status.get("drift") or {}
        events: list[tuple[str, Any]] = []
        with self._lock:
            p = self.picture
            p["devices_t"] = status.get("devices_t")
            if devices != p["devices"]:
                p["devices"] = devices
                events.append(("devices", {"devices": devices, "t": p["devices_t"]}))
            if calibrations != p["calibrations"]:
                p["calibrations"] = calibrations
                events.append(("calibrations", calibrations))
            if sensor != p["sensor_calibrations"]:
                p["sensor_calibrations"] = sensor
                events.append(("sensor_calibrations", sensor))
            if warnings != p["warnings"]:
                p["warnings"] = warnings
                events.append(("warnings", warnings))
            if drift != p["drift"]:
                p["drift"] = drift
                events.append(("drift", drift))
            if p["state"] is None:  # no state publication seen yet: start from the status
                p["state"], p["reason"] = status.get("state"), status.get("reason")
                p["prompt"] = status.get("prompt")
                events.append(("state", {"state": p["state"], "reason": p["reason"], "t": None}))
        for kind, data in events:
            self._emit(kind, data)

    def _load_latest_result(self) -> None:
        try:
            replies = self.session.get(
                keys.latest_results(self.station),
                timeout=self.reply_timeout_s,
                accept_replies=zenoh.ReplyKeyExpr.ANY,
                consolidation=zenoh.ConsolidationMode.NONE,
            )
            results = [
                r
                for r in (_load(x.ok.payload.to_string()) for x in replies if x.ok is not None)
                if isinstance(r, dict) and "cycle" in r
            ]
        except zenoh.ZError as exc:
            log.warning("history: %s", exc)
            return
        if results:
            newest = max(results, key=lambda r: (str(r.get("finished")), r.get("cycle", 0)))
            with self._lock:
                if self.picture["result"] is None:
                    self.picture["result"], self.picture["plan"] = newest, _plan(newest)

    # commands
    def command_sync(self, name: str, payload: dict[str, Any]) -> dict[str, Any]:
        """`cmd/<name>`: `{"ok": True, "reply": {...}}` or `{"ok": False, "error": text}`.

        The error is the daemon's `error` text verbatim, or says that no reply came.
        """
        key = keys.command(self.station, name)
        try:
            replies = self.session.get(
                key, payload=json.dumps(payload), timeout=self.reply_timeout_s
            )
            for reply in replies:
                if reply.ok is None:
                    text = reply.err.payload.to_string()  # type: ignore[union-attr]  # zenoh: err is set when ok is None
                    if text == "Timeout":
                        break
                    data = _load(text)
                    error = data.get("error") if isinstance(data, dict) else None
                    return {"ok": False, "error": error or text}
                data = _load(reply.ok.payload.to_string())
                if not isinstance(data, dict) or not isinstance(data.get("ok"), bool):
                    return {"ok": False, "error": f"{key}: reply without a boolean 'ok'"}
                if not data["ok"]:
                    return {"ok": False, "error": str(data.get("error", "no error text"))}
                return {"ok": True, "reply": data}
        except zenoh.ZError as exc:
            return {"ok": False, "error": f"{key}: {exc}"}
        return {
            "ok": False,
            "error": f"no reply on {key} within {self.reply_timeout_s:g} s",
        }

    async def command(self, name: str, payload: dict[str, Any]) -> dict[str, Any]:
        return await asyncio.to_thread(self.command_sync, name, payload)
