"""`stationctl drift-check [--robots r1,r2] [--json] [--timeout S]`: `cmd/drift-check`;
follows the station's state until it is back in idle, then prints each checked robot's last
check from `status.drift` (time, drift from the reference, threshold, ok). A check that did
not end in idle (a robot without calibration, a fault) exits 1 with the reason."""

from __future__ import annotations

import argparse
import json
import sys

from station.api.models import State
from station.cli.connection import StationClient, connection_parent, follow_run
from station.cli.options import guarded, key_chunk, positive_float
from station.cli.render import drift_line


def robot_list(text: str) -> list[str]:
    """`r1,r3` -> ["r1", "r3"] (safe key chunks)."""
    return [key_chunk(part) for part in text.split(",")]


def run_drift_check(args: argparse.Namespace) -> int:
    payload = {"robots": args.robots} if args.robots else {}
    with StationClient(args) as client:
        events = client.subscribe(client.keys.state)
        reply = client.command("drift-check", payload)
        run_id, robots = str(reply["run_id"]), list(reply["robots"])
        print(f"{run_id} started on station {client.station}: {', '.join(robots)}", file=sys.stderr)
        try:
            follow_run(
                client, events, run_id, args.timeout, running={State.MEASURING}, finished="done"
            )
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
