"""`plant-collector`: station results and calibrations from the Zenoh mesh into PostgreSQL.

    plant-collector --dsn "host=/run/postgresql dbname=plant" --zenoh-config FILE
    plant-collector --dsn ... --connect tcp/127.0.0.1:7446

The connection string may also come from `$PLANT_DSN` (libpq's own `PG*` variables and
`~/.pgpass` apply as usual). Migrates the database, then runs until SIGTERM/SIGINT, when it
commits what is queued and stops. Under systemd (Type=notify) it sends READY=1 once the
database is migrated and the subscriptions are declared.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading

from station.api.keys import HISTORY_LIMIT_DEFAULT, HISTORY_LIMIT_MAX
from station.plant.collector import Collector
from station.plant.db import MigrationError, PlantDb
from station.plant.writer import Writer
from station.sdnotify import Notifier
from station.zenoh_session import open_session

log = logging.getLogger("plant-collector")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="plant-collector", description=__doc__.split("\n")[0])
    p.add_argument("--dsn", default=os.environ.get("PLANT_DSN"), help="libpq connection string")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT")
    p.add_argument("--zenoh-config", help="JSON5 Zenoh session config (config/zenoh/plant/)")
    p.add_argument("--max-batch", type=int, default=500, help="samples per transaction at most")
    p.add_argument("--writers", type=int, default=2, help="writer threads, each its own connection")
    p.add_argument("--backfill-timeout-s", type=float, default=10.0)
    p.add_argument(
        "--backfill-page",
        type=int,
        default=HISTORY_LIMIT_DEFAULT,
        help="results per history query (1..1000)",
    )
    p.add_argument(
        "--reconcile-s",
        type=float,
        default=0.0,
        help="also backfill every alive station this often (0: only when a station appears)",
    )
    p.add_argument("--stats-s", type=float, default=60.0, help="log the counters this often")
    p.add_argument("--log-level", default="INFO")
    args = p.parse_args(argv)
    if not args.dsn:
        p.error("--dsn (or $PLANT_DSN) is required")
    if not 1 <= args.backfill_page <= HISTORY_LIMIT_MAX:
        p.error(f"--backfill-page: 1..{HISTORY_LIMIT_MAX}, got {args.backfill_page}")
    if args.writers < 1:
        p.error(f"--writers: at least 1, got {args.writers}")
    if not args.connect and not args.zenoh_config:
        p.error("give --connect ENDPOINT or --zenoh-config FILE")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(
        level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    notifier = Notifier()
    writer = Writer(args.dsn, max_batch=args.max_batch, writers=args.writers)
    try:
        writer.start()
    except MigrationError as exc:
        log.error("database schema: %s", exc)
        return 2
    session = open_session(connect=args.connect, config_file=args.zenoh_config)
    collector = Collector(
        session,
        writer,
        lambda: PlantDb(args.dsn),
        backfill_timeout_s=args.backfill_timeout_s,
        reconcile_s=args.reconcile_s,
        backfill_page=args.backfill_page,
    )
    collector.start()
    notifier.ready("collecting")
    log.info("plant-collector ready")
    while not stop.wait(args.stats_s):
        log.info("counters: %s, stations alive: %d", writer.counters, len(collector.alive))
    notifier.stopping("stopping")
    collector.close()
    session.close()
    writer.stop()
    log.info("stopped; counters: %s", writer.counters)
    return 0


if __name__ == "__main__":
    sys.exit(main())
