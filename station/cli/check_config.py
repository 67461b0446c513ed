"""`stationctl check-config FILE`: validate a config file, print OK or every error (exit 1)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from station.config import ConfigError, load_station_config, read_toml

# kind -> (top-level key that identifies the kind, loader that validates a file of that kind)
CONFIG_KINDS: dict[str, tuple[str, Callable[[Path], object]]] = {
    "station": ("station", load_station_config),
}


def detect_kind(path: Path) -> str:
    """The config kind of a file from its distinctive top-level table."""
    data = read_toml(path)
    for kind, (key, _) in CONFIG_KINDS.items():
        if key in data:
            return kind
    keys = ", ".join(f"[{key}]" for key, _ in CONFIG_KINDS.values())
    raise ConfigError([f"{path}: unknown config kind: none of the top-level tables {keys}"])


def check(path: Path, kind: str | None = None) -> list[str]:
    """Every error of the file as a line; empty when it is valid."""
    try:
        kind = kind or detect_kind(path)
        CONFIG_KINDS[kind][1](path)
    except ConfigError as exc:
        return exc.errors
    return []


def run(args: argparse.Namespace) -> int:
    errors = check(Path(args.file), args.kind)
    if errors:
        for line in errors:
            print(line)
        return 1
    print("OK")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("check-config", help="validate a config file")
    p.add_argument("file", help="TOML config file")
    p.add_argument("--kind", choices=sorted(CONFIG_KINDS), help="config kind (default: detect)")
    p.set_defaults(func=run)
