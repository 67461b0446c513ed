"""`python -m station.tools.router --listen tcp/127.0.0.1:7447`: a Zenoh router in Python.

A zenoh-python session in router mode routes between client sessions, so a station PC (or a
test) needs no separate zenohd. Multicast scouting is off. Stops on SIGTERM/SIGINT.
"""

from __future__ import annotations

import argparse
import signal
import threading

from station.zenoh_session import DEFAULT_ROUTER, run_router


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m station.tools.router")
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT")
    args = parser.parse_args()
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    session = run_router(args.listen or [DEFAULT_ROUTER])
    print(f"zenoh router listening on {', '.join(args.listen or [DEFAULT_ROUTER])}", flush=True)
    stop.wait()
    session.close()


if __name__ == "__main__":
    main()
