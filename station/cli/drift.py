"""`stationctl drift-check [--robots r1,r2] [--json] [--timeout S]`: `cmd/drift-check`;
follows the station's state until it is back in idle, then prints each checked robot's last
check from `status.drift` (time, drift from the reference, threshold, ok). A check that did
not end in idle (a robot without calibration, a fault) exits 1 with the reason."""

from __future__ import annotations

import argparse
import json
import queue
import sys
import time

from station.api.models import State
from station.cli.connection import StationClient, StationError, connection_parent
from station.cli.options import guarded, key_chunk, positive_float
from station.cli.render import drift_line


def robot_list(text: str) -> list[str]:
    """`r1,r3` -> ["r1", "r3"] (safe key chunks)."""
    return [key_chunk(part) for part in text.split(",")]


def _follow(
    client: StationClient, events: queue.Queue[tuple[str, str]], run_id: str, timeout_s: float
) -> str:
    """The idle reason once the drift run has ended (StationError if it ends otherwise)."""
    deadline = time.monotonic() + timeout_s
    started = False
    while (left := deadline - time.monotonic()) > 0:
        try:
            key, text = events.get(timeout=left)
        except queue.Empty:
            break
        if client.keys.topic_of(key) != "state":
            continue
        msg = json.loads(text)
        state, reason = msg.get("state"), msg.get("reason") or ""
        if state == State.MEASURING and run_id in reason:
            started = True
        elif started and state in (State.IDLE, State.FAULT, State.STOPPING):
            if state == State.IDLE and "done" in reason:
                return reason
            raise StationError(f"{run_id} ended in state {state}: {reason}")
    raise StationError(f"{run_id} not finished within {timeout_s:g} s (`stationctl abort`)")


def run_drift_check(args: argparse.Namespace) -> int:
    payload = {"robots": args.robots} if args.robots else {}
    with StationClient(args) as client:
        events = client.subscribe(client.keys.state)
        reply = client.command("drift-check", payload)
        run_id, robots = str(reply["run_id"]), list(reply["robots"])
        print(f"{run_id} started on station {client.station}: {', '.join(robots)}", file=sys.stderr)
        try:
            _follow(client, events, run_id, args.timeout)
        finally:
            drift = client.command("status").get("drift") or {}
            checks = {r: drift.get(r) for r in robots}
            if args.json:
                print(json.dumps(checks, indent=2, sort_keys=True))
            else:
                print("\n".join(drift_line(r, c) for r, c in checks.items()))
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    conn = connection_parent()
    p = subparsers.add_parser(
        "drift-check", parents=[conn], help="measure the reference artefacts: drift per robot"
    )
    p.add_argument("--robots", type=robot_list, help="comma-separated (default: every robot)")
    p.add_argument("--json", action="store_true", help="print the checks as JSON")
    p.add_argument(
        "--timeout", type=positive_float, default=600.0, metavar="S", help="wait (600 s)"
    )
    p.set_defaults(func=guarded(run_drift_check))
