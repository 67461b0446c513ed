"""Shared bench helpers: timing medians, a printed table and the `--json PATH` output."""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

NOT_MEASURED = "not measured"


def median_time_s(fn: Callable[[], object], repeats: int, inner: int = 1) -> float:
    """Median over `repeats` runs of the wall time of `inner` calls of fn, per call, in s."""
    fn()  # warm-up: imports, caches, JIT of lazily built structures
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        samples.append((time.perf_counter() - t0) / inner)
    return statistics.median(samples)


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--json", type=Path, metavar="PATH", help="write the figures as JSON")
    return p


def machine() -> dict[str, Any]:
    import os

    return {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
    }


def report(
    title: str,
    figures: Mapping[str, float | None],
    json_path: Path | None,
    extra: dict[str, Any] | None = None,
) -> None:
    """Print `figures` as a two-column table and write them (with the machine and `extra`, e.g.
    the settings of the run) to json_path. A None figure was not measured: printed as such,
    written as JSON null."""
    width = max(len(k) for k in figures)
    print(title)
    print("-" * (width + 16))
    for key, value in figures.items():
        print(f"{key:<{width}}  {NOT_MEASURED if value is None else f'{value:>12.6g}'}")
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        payload = {
            "figures": figures,
            **(extra or {}),
            "machine": machine(),
            "date": time.strftime("%Y-%m-%d"),
        }
        json_path.write_text(json.dumps(payload, indent=2) + "\n")
        print(f"wrote {json_path}")


def dump(out: Mapping[str, Any], json_path: Path | None) -> None:
    """Print `out["figures"]` (any JSON values: counts, pairs, flags) as `key value` lines and
    write `out` whole (figures, the run's records, machine, command) to json_path."""
    width = max(len(k) for k in out["figures"])
    for key, value in out["figures"].items():
        print(f"{key:<{width}}  {value}")
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(out, indent=2) + "\n")
        print(f"wrote {json_path}")
