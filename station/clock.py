"""Wall-clock time stamps as the station writes them."""

import time


def utc_now() -> str:
    """ISO 8601 UTC timestamp with milliseconds, e.g. 2026-12-13T03:52:00.123Z."""
    t = time.time()
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t)) + f".{int(t % 1 * 1000):03d}Z"
