"""`stationctl measure` and `stationctl calibrate`: start a run and follow its publications.

- `measure [--body-id ID] [--timeout S] [--json]`: sends `cmd/measure` (`{"body_id": ...}` when
  given, else the PLC's id), draws a progress bar on stderr from `progress` (kind "feature",
  this cycle), and prints the results table when `results/<body_id>` of this cycle arrives
  (or, every BACKFILL_S without it, when the history has it: a put lost in a router outage);
  `--json` prints only the result payload on stdout. Exit 0 with a result (whatever its
  verdict), 1 when refused, when the station returns to idle or fault without a result, or at
  the timeout (default 600 s; the cycle itself goes on, `stationctl abort` stops it).
- `calibrate --method posture|kinematic|kinematic_compensated|sensor --robots r1,r2 [--watch]
  [--timeout S]`: sends `cmd/calibrate`, prints each `prompt` of the run; a prompt that
  expects "ack" is acknowledged (`cmd/ack`) when the operator presses Enter (an ack says the
  action is done, so nothing acknowledges on its own), or not at all with `--watch` (another
  console or the sim operator acks);
  a prompt that expects "points" is answered by the instrument (no ack). Rejected steps and
  step results from `progress` are printed as they come. Ends when the state returns to idle
  (exit 0 when every robot's `calibration/<robot>` arrived, printing the summaries) or fault
  (exit 1); default timeout 3600 s.
"""

from __future__ import annotations

import argparse
import json
import queue
import sys
import threading
import time
from typing import Any, TextIO

from station.api.models import RUNNING_STATES, CalibrationMethod, State
from station.cli.connection import StationClient, StationError, connection_parent
from station.cli.options import guarded, name_list, positive_float
from station.cli.render import (
    brief,
    calibration_text,
    feature_label,
    progress_bar,
    prompt_text,
    result_table,
)

FINISHED = frozenset({State.IDLE, State.FAULT, State.STOPPING})
GRACE_S = 3.0  # after the state is back to idle: how long to wait for the result publication
BACKFILL_S = 2.0  # no result yet: ask the history this often (a put lost in a router outage)
METHODS = tuple(CalibrationMethod)


class BarWriter:
    """A progress bar on a terminal (redrawn with CR), or a line per tenth on a pipe or file."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.tty = stream.isatty()
        self._width = 0
        self._tenth = -1

    def update(self, done: int, total: int, label: str) -> None:
        text = progress_bar(done, total, label)
        if self.tty:
            self.stream.write("\r" + text.ljust(self._width))
            self._width = len(text)
        else:
            tenth = (10 * done) // total if total > 0 else 10
            if tenth == self._tenth:
                return
            self._tenth = tenth
            self.stream.write(text + "\n")
        self.stream.flush()

    def finish(self) -> None:
        if self.tty and self._width:
            self.stream.write("\n")
            self.stream.flush()


def _load(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return None


def _next(events: queue.Queue[tuple[str, Any]], deadline: float) -> tuple[str, Any] | None:
    """The next (key, parsed payload) before `deadline` (monotonic), or None at the deadline."""
    remaining = deadline - time.monotonic()
    if remaining <= 0:
        return None
    try:
        key, text = events.get(timeout=remaining)
    except queue.Empty:
        return None
    return key, (text if key == "stdin" else _load(text))


def run_measure(args: argparse.Namespace) -> int:
    with StationClient(args) as client:
        k = client.keys
        events = client.subscribe(k.progress, k.state, k.results())
        reply = client.command("measure", {"body_id": args.body_id} if args.body_id else {})
        cycle = reply.get("cycle")
        if not args.json:
            print(f"cycle {cycle} started on station {client.station}", file=sys.stderr)
        result = _follow_cycle(client, events, cycle, args)
    if args.json:
        print(json.dumps(result, indent=2, sort_keys=True))
    else:
        print(result_table(result))
    return 0


def _follow_cycle(
    client: StationClient,
    events: queue.Queue[tuple[str, Any]],
    cycle: Any,
    args: argparse.Namespace,
) -> dict[str, Any]:
    bar = None if args.json else BarWriter(sys.stderr)
    deadline = time.monotonic() + args.timeout
    started, ended = False, None
    next_backfill = time.monotonic() + BACKFILL_S
    try:
        while True:
            item = _next(events, min(deadline, next_backfill))
            if item is None:  # the deadline, or time to look in the history
                found = _backfill(client, cycle)
                if found is not None:
                    return found
                if time.monotonic() >= deadline:
                    break
                next_backfill = time.monotonic() + BACKFILL_S
                continue
            key, msg = item
            if not isinstance(msg, dict):
                continue
            what = client.keys.topic_of(key)
            if what == "results" and msg.get("cycle") == cycle:
                return msg
            if what == "progress" and msg.get("kind") == "feature" and msg.get("cycle") == cycle:
                if bar is not None:
                    bar.update(
                        int(msg.get("done", 0)),
                        int(msg.get("total", 0)),
                        feature_label(msg.get("feature") or {}),
                    )
            elif what == "state":
                state = msg.get("state")
                if state in RUNNING_STATES:
                    started = True
                elif state in FINISHED and started and ended is None:
                    ended = (state, msg.get("reason") or "")
                    deadline = min(deadline, time.monotonic() + GRACE_S)
    finally:
        if bar is not None:
            bar.finish()
    if ended is not None:
        state, reason = ended
        raise StationError(
            f"cycle {cycle} ended in state {state}"
            + (f" ({reason})" if reason else "")
            + " without a result"
        )
    raise StationError(
        f"no result of cycle {cycle} within {args.timeout:g} s (the cycle goes on at the "
        "station; `stationctl abort` stops it)"
    )


def _backfill(client: StationClient, cycle: Any) -> dict[str, Any] | None:
    """This cycle's result from the history (result ids are `<station>-<cycle:06d>-<body>`),
    or None while the history does not have it or does not answer."""
    if not isinstance(cycle, int):
        return None
    try:
        rows = client.history("results", f"*/{client.station}-{cycle:06d}-$*")
    except StationError:  # no record matches yet, or no answer (the router is down)
        return None
    return next((r for r in rows if r.get("cycle") == cycle), None)


def _read_stdin(events: queue.Queue[tuple[str, Any]]) -> None:
    """Lines typed by the operator into the event queue; None at end of input (or none)."""
    for line in sys.stdin or ():
        events.put(("stdin", line))
    events.put(("stdin", None))


def run_calibrate(args: argparse.Namespace) -> int:
    robots = args.robots
    with StationClient(args) as client:
        k = client.keys
        events = client.subscribe(k.prompt, k.state, k.progress, k.calibration())
        reply = client.command("calibrate", {"method": args.method, "robots": robots})
        run_id = reply.get("run_id")
        print(f"calibration {run_id} ({args.method}, {', '.join(robots)}) started")
        if not args.watch:
            threading.Thread(target=_read_stdin, args=(events,), daemon=True).start()
        stored, ended = _follow_calibration(client, events, run_id, robots, args)
    for robot in robots:
        print(calibration_text(robot, stored.get(robot)))
    state, reason = ended
    missing = [r for r in robots if r not in stored]
    if state != "idle" or missing:
        raise StationError(
            f"calibration {run_id} ended in state {state}"
            + (f" ({reason})" if reason else "")
            + (f"; no calibration stored for {', '.join(missing)}" if missing else "")
        )
    return 0


def _follow_calibration(
    client: StationClient,
    events: queue.Queue[tuple[str, Any]],
    run_id: Any,
    robots: list[str],
    args: argparse.Namespace,
) -> tuple[dict[str, Any], tuple[str, str]]:
    """Prompts, acks and progress until the state is back to idle; (summaries, end state)."""
    deadline = time.monotonic() + args.timeout
    stored: dict[str, Any] = {}
    pending: dict[str, Any] | None = None
    started, ended = False, None
    while (item := _next(events, deadline)) is not None:
        key, msg = item
        if key == "stdin":
            if msg is None:
                if pending is not None:
                    print("stdin closed: prompt left for another operator to acknowledge")
            elif pending is not None:
                _ack(client, pending)
                pending = None
            continue
        if not isinstance(msg, dict):
            continue
        what = client.keys.topic_of(key)
        if what == "prompt" and msg.get("run_id") == run_id:
            print(prompt_text(msg), flush=True)
            if msg.get("expects") == "ack" and not args.watch:
                pending = msg
                print("  press Enter when done", flush=True)
            elif msg.get("expects") != "ack":
                print(
                    f"  (answered by the {msg.get('instrument') or 'instrument'}: "
                    f"{msg.get('points') or 'its'} points)",
                    flush=True,
                )
        elif (
            what == "progress" and msg.get("kind") == "calibration" and msg.get("run_id") == run_id
        ):
            _show_event(msg.get("event") or {})
        elif what == "calibration":
            robot = msg.get("robot") or key.rsplit("/", 1)[1]
            if robot in robots:  # a sensor calibration is published beside the global one
                field = "sensor_calibration" if args.method == "sensor" else "calibration"
                stored[robot] = msg.get(field)
                if ended is not None and all(r in stored for r in robots):
                    break
        elif what == "state":
            state = msg.get("state")
            if state in RUNNING_STATES:
                started = True
            elif state in FINISHED and started and ended is None:
                ended = (state, msg.get("reason") or "")
                if state != "idle" or all(r in stored for r in robots):
                    break
                deadline = min(deadline, time.monotonic() + GRACE_S)
    if ended is None:
        raise StationError(
            f"calibration {run_id} still running after {args.timeout:g} s (it goes on at "
            "the station; `stationctl abort` stops it)"
        )
    return stored, ended


def _ack(client: StationClient, prompt: dict[str, Any]) -> None:
    try:
        reply = client.command("ack", {"run_id": prompt.get("run_id"), "seq": prompt.get("seq")})
        print(f"  acknowledged [{reply.get('acked', prompt.get('seq'))}]", flush=True)
    except StationError as exc:  # e.g. the sim operator acknowledged first
        print(f"  ack [{prompt.get('seq')}] not taken: {exc}", file=sys.stderr, flush=True)


def _show_event(event: dict[str, Any]) -> None:
    kind = event.get("kind")
    if kind == "rejected":
        print(f"  {event.get('step')}: rejected, {event.get('reason')}", flush=True)
    elif kind == "result":
        scalars = {k: v for k, v in event.items() if k not in ("t", "kind", "step")}
        print(f"  {event.get('step')}: done {brief(scalars)}".rstrip(), flush=True)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    conn = connection_parent()
    p = subparsers.add_parser("measure", parents=[conn], help="measure a body, show the results")
    p.add_argument("--body-id", help="body id to use instead of the PLC's")
    p.add_argument(
        "--timeout",
        type=positive_float,
        default=600.0,
        metavar="S",
        help="seconds to wait for the result (default 600)",
    )
    p.add_argument("--json", action="store_true", help="print only the result JSON")
    p.set_defaults(func=guarded(run_measure))

    p = subparsers.add_parser("calibrate", parents=[conn], help="run a guided calibration")
    p.add_argument("--method", choices=METHODS, required=True)
    p.add_argument(
        "--robots", type=name_list, required=True, help="comma-separated robot names, e.g. r1,r2"
    )
    p.add_argument(
        "--watch",
        action="store_true",
        help="only show prompts and progress; someone else acknowledges (e.g. the sim operator)",
    )
    p.add_argument(
        "--timeout",
        type=positive_float,
        default=3600.0,
        metavar="S",
        help="seconds to wait for the end of the run (default 3600)",
    )
    p.set_defaults(func=guarded(run_calibrate))
