"""`stationd --config FILE`: run the station daemon until SIGTERM or SIGINT."""

from __future__ import annotations

import argparse
import asyncio
import ctypes
import logging
import os
import signal
import sys
from collections.abc import Sequence

import zenoh

from station.config import ConfigError
from station.daemon.service import StationDaemon

# glibc's malloc arenas: by default up to 8 per core, one more for each thread that allocates
# while the others' are busy (vision, CAN, Zenoh threads), and what is freed in one stays mapped
# for it; two arenas for two cores held RSS after the cycles 7 MB lower at the same idle RSS
# (bench_daemon, docs/RESULTS.md). An explicit MALLOC_ARENA_MAX in the environment wins.
MALLOC_ARENAS = 2
M_ARENA_MAX = -8  # mallopt's parameter number (malloc.h)


def limit_malloc_arenas(arenas: int = MALLOC_ARENAS) -> bool:
    """Cap glibc's malloc arenas (before the daemon starts its threads); False where the C
    library has no mallopt (not glibc) or MALLOC_ARENA_MAX is set."""
    if "MALLOC_ARENA_MAX" in os.environ:
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(M_ARENA_MAX, arenas))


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
    limit_malloc_arenas()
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
