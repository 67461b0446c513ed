"""`python -m station.plant.router --config FILE [--listen EP] [--connect EP] [--credentials
FILE] [--dictionary FILE]`: a mesh router.

A zenoh-python session in router mode from a JSON5 config of `config/zenoh/plant/` (a station
router that connects to the plant router, or the plant router itself); `--listen`/`--connect`
replace the file's endpoints (the tests and the benchmark pick free loopback ports);
`--credentials` names a `{"user", "password"}` file (station.tools.credentials) this router logs
in with where it connects (the plant router as `plant` at a station router), `--dictionary` the
`user:password` file its own clients log in with (a router that logs in somewhere checks every
session that connects to it, so it needs one). Multicast scouting is off whatever the file says.
Stops on SIGTERM/SIGINT.
"""

from __future__ import annotations

import argparse
import json
import signal
import threading

import zenoh

from station.zenoh_session import load_credentials, session_config


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m station.plant.router")
    parser.add_argument("--config", help="JSON5 router config")
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT")
    parser.add_argument("--credentials", metavar="FILE", help="user/password to log in with")
    parser.add_argument("--dictionary", metavar="FILE", help="its clients' user/password file")
    args = parser.parse_args()
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    creds = load_credentials(args.credentials) if args.credentials else None
    conf = session_config("router", args.connect, args.listen, args.config, creds)
    if args.dictionary:
        conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(args.dictionary))
    session = zenoh.open(conf)
    print(f"zenoh router: listen {args.listen}, connect {args.connect}", flush=True)
    stop.wait()
    session.close()


if __name__ == "__main__":
    main()
