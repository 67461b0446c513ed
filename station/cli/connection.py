"""How `stationctl` reaches a station: Zenoh connection options and a small command client.

Options every operator command takes: `--connect tcp/HOST:PORT` (a router or the daemon;
default tcp/127.0.0.1:7447) or `--zenoh-config FILE` (a Zenoh JSON5 config; `--connect` given
as well overrides its endpoints), `--station ID` (default: `station.id` of
`config/station.toml` in the working directory, else of /etc/stationd/station.toml, else
`sim1`) and `--reply-timeout S` (seconds to wait for a command's reply, default 5). Sessions
are clients opened through `station.zenoh_session.open_session` (multicast scouting off).
Keys and payloads are those of `station.api` (docs/zenoh-api.md).
"""

from __future__ import annotations

import argparse
import json
import queue
import re
import sys
import time
import tomllib
from collections.abc import Collection
from pathlib import Path
from typing import Any, cast

import zenoh

from station.api.keys import StationKeys
from station.api.models import SAFE_KEY_CHUNK as SAFE_KEY_CHUNK_PATTERN
from station.api.models import State
from station.zenoh_session import DEFAULT_ROUTER, CredentialsError, open_session

DEFAULT_STATION = "sim1"
SAFE_KEY_CHUNK = re.compile(SAFE_KEY_CHUNK_PATTERN)
STATION_CONFIGS = (Path("config/station.toml"), Path("/etc/stationd/station.toml"))


class StationError(RuntimeError):
    """The station could not be reached, did not answer, or refused (message says which)."""


def connection_parent() -> argparse.ArgumentParser:
    """A parent parser holding the connection options (use with `parents=[...]`)."""
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group("connection")
    g.add_argument(
        "--connect",
        metavar="ENDPOINT",
        action="append",
        help=f"Zenoh endpoint to connect to, repeatable (default {DEFAULT_ROUTER})",
    )
    g.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 config file")
    g.add_argument(
        "--zenoh-credentials",
        metavar="FILE",
        help="Zenoh user/password file of your principal, mode 0600 (docs/security.md; "
        "default: $STATION_ZENOH_CREDENTIALS)",
    )
    g.add_argument("--station", metavar="ID", help="station id (default: from station.toml)")
    g.add_argument(
        "--reply-timeout",
        metavar="S",
        type=float,
        default=5.0,
        help="seconds to wait for a command reply (default 5)",
    )
    return p


def station_id(args: argparse.Namespace, configs: tuple[Path, ...] = STATION_CONFIGS) -> str:
    """`--station`, else `station.id` of the first station config found, else `sim1`."""
    if args.station:
        if not SAFE_KEY_CHUNK.match(args.station):
            raise StationError(
                f"--station: expected 1-64 letters, digits, '_' or '-', got {args.station!r}"
            )
        return cast(str, args.station)
    for path in configs:
        if path.is_file():
            try:
                data = tomllib.loads(path.read_text())
            except (OSError, tomllib.TOMLDecodeError) as exc:
                raise StationError(f"{path}: cannot read the station id: {exc}") from None
            sid = data.get("station", {}).get("id")
            if not isinstance(sid, str) or not SAFE_KEY_CHUNK.match(sid):
                raise StationError(
                    f"{path}: station.id: expected 1-64 letters, digits, '_' or '-', got {sid!r}"
                )
            return sid
    return DEFAULT_STATION


class StationClient:
    """A Zenoh client session to one station: commands, history queries, subscriptions."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.station = station_id(args)
        self.keys = StationKeys(self.station)
        self.reply_timeout_s = float(args.reply_timeout)
        connect = args.connect or ([] if args.zenoh_config else [DEFAULT_ROUTER])
        try:
            self.session = open_session(
                "client",
                connect=connect,
                config_file=args.zenoh_config,
                credentials_file=args.zenoh_credentials,
            )
        except zenoh.ZError as exc:
            where = ", ".join(connect) or args.zenoh_config
            raise StationError(f"cannot open a Zenoh session to {where}: {exc}") from None
        except CredentialsError as exc:
            raise StationError(f"credentials: {exc}") from None
        self._subscribers: list[Any] = []

    def __enter__(self) -> StationClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        for sub in self._subscribers:
            sub.undeclare()
        self._subscribers.clear()
        self.session.close()

    def command(self, name: str, payload: dict[str, Any] | None = None) -> dict[str, Any]:
        """Send `cmd/<name>` and return its ok reply; StationError on refusal or silence."""
        key = self.keys.command(name)
        body = json.dumps(payload or {})
        for reply in self.session.get(key, payload=body, timeout=self.reply_timeout_s):
            if reply.ok is None:
                text = reply.err.payload.to_string()  # type: ignore[union-attr]  # zenoh: err is set when ok is None
                if text == "Timeout":  # zenoh's own error reply when the timeout expires
                    break
                data = _maybe_json(text)
                error = data.get("error") if isinstance(data, dict) else None
                raise StationError(f"{name} refused: {error or text}")
            data = _json(reply.ok.payload.to_string(), key)
            if not isinstance(data, dict) or not isinstance(data.get("ok"), bool):
                raise StationError(f"{key}: reply without a boolean 'ok': {data!r}")
            if not data["ok"]:
                raise StationError(f"{name} refused: {data.get('error', 'no error text')}")
            return data
        raise StationError(
            f"no reply on {key} within {self.reply_timeout_s:g} s (is stationd running for "
            f"station {self.station!r}?)"
        )

    def require_alive(self) -> None:
        """StationError unless the daemon's liveliness token (`alive`) is present."""
        key = self.keys.alive
        for reply in self.session.liveliness().get(key, timeout=self.reply_timeout_s):
            if reply.ok is not None:
                return
        raise StationError(f"station {self.station!r} is not running (no liveliness token {key})")

    def history(
        self, kind: str, rest: str = "**", timeout_s: float | None = None
    ) -> list[dict[str, Any]]:
        """Every reply to a history query (`history/<kind>/<rest>`, e.g. results/<body_id>).

        The daemon answers on keys below the query (`.../<body_id>/<result_id>`), so the query
        accepts replies on any key.
        """
        key = self.keys.history(kind, rest)
        out: list[dict[str, Any]] = []
        replies = self.session.get(
            key,
            timeout=timeout_s or self.reply_timeout_s,
            accept_replies=zenoh.ReplyKeyExpr.ANY,
            consolidation=zenoh.ConsolidationMode.NONE,
        )
        for reply in replies:
            if reply.ok is None:
                text = reply.err.payload.to_string()  # type: ignore[union-attr]  # zenoh: err is set when ok is None
                if text == "Timeout":
                    raise StationError(
                        f"{key}: history incomplete after {timeout_s or self.reply_timeout_s:g} s "
                        f"({len(out)} replies)"
                    )
                raise StationError(f"{key}: {text}")
            data = _json(reply.ok.payload.to_string(), str(reply.ok.key_expr))
            if not isinstance(data, dict):
                raise StationError(f"{reply.ok.key_expr}: expected a JSON object")
            out.append(data)
        return out

    def subscribe(self, *keys: str) -> queue.Queue[tuple[str, str]]:
        """Publications on `keys` (key expressions of `self.keys`) as (key, text), in order.

        One subscriber on the station's `**`: zenoh-python runs each subscriber's callback on
        its own thread, so samples of separate subscribers can overtake each other (a result
        before the last progress). The callback only filters and enqueues; it never blocks.
        """
        q: queue.Queue[tuple[str, str]] = queue.Queue()
        wanted = [zenoh.KeyExpr(key) for key in keys]

        def on_sample(sample: zenoh.Sample) -> None:
            if any(k.intersects(sample.key_expr) for k in wanted):
                q.put_nowait((str(sample.key_expr), sample.payload.to_string()))

        self._subscribers.append(self.session.declare_subscriber(self.keys.everything, on_sample))
        return q


def _maybe_json(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return None


def _json(text: str, where: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise StationError(f"{where}: reply is not JSON ({exc})") from None


def follow_run(
    client: StationClient,
    events: queue.Queue[tuple[str, Any]],
    run_id: str,
    timeout_s: float,
    *,
    running: Collection[str],
    finished: str,
    echo: bool = False,
) -> str:
    """The idle reason once the run `run_id` has ended, from the state publications on
    `events`: started when a state of `running` names the run, done when idle with `finished`
    in the reason (StationError if it ends otherwise or not within `timeout_s`). `echo` prints
    each new reason of the run to stderr."""
    deadline = time.monotonic() + timeout_s
    started, last = False, ""
    while (left := deadline - time.monotonic()) > 0:
        try:
            key, text = events.get(timeout=left)
        except queue.Empty:
            break
        if client.keys.topic_of(key) != "state":
            continue
        msg = json.loads(text)
        state, reason = msg.get("state"), msg.get("reason") or ""
        if state in running and run_id in reason:
            started = True
            if echo and reason != last:
                print(reason, file=sys.stderr)
                last = reason
        elif started and state in (State.IDLE, State.FAULT, State.STOPPING):
            if state == State.IDLE and finished in reason:
                return str(reason)
            raise StationError(f"{run_id} ended in state {state}: {reason}")
    raise StationError(
        f"{run_id} not finished within {timeout_s:g} s (it goes on at the station; "
        "`stationctl abort` stops it)"
    )
