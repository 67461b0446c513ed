"""`stationd --config FILE`: run the station daemon until SIGTERM or SIGINT."""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys
from collections.abc import Sequence

import zenoh

from station.config import ConfigError
from station.daemon.service import StationDaemon


async def run(config: str, connect: list[str]) -> int:
    daemon = StationDaemon(config, connect)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    try:
        await daemon.start()
    except zenoh.ZError as exc:
        await daemon.stop("no Zenoh session")  # the devices it connected are closed again
        endpoints = ", ".join(connect or daemon.config.zenoh.connect) or "the config's endpoints"
        print(f"stationd: cannot open the Zenoh session to {endpoints}: {exc}", file=sys.stderr)
        return 1
    await stop.wait()
    await daemon.stop()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="stationd", description="Station controller daemon.")
    parser.add_argument("--config", required=True, help="station config (TOML)")
    parser.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to connect to (overrides the config's)",
    )
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    logging.getLogger("can.interfaces.socketcand").setLevel(logging.ERROR)
    try:
        return asyncio.run(run(args.config, args.connect))
    except ConfigError as exc:
        print("\n".join(exc.errors), file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
