"""stationd's process settings (station/daemon/main.py): the malloc arena cap."""

from __future__ import annotations

import ctypes
import json
import os
import subprocess
import sys

import pytest

from station.daemon.main import limit_malloc_arenas

ARENAS = """
import ctypes, threading
from station.daemon.main import limit_malloc_arenas
print(limit_malloc_arenas(), flush=True)
def work():
    for _ in range(100):
        [bytearray(1000) for _ in range(2000)]
threads = [threading.Thread(target=work) for _ in range(8)]
[t.start() for t in threads]
[t.join() for t in threads]
ctypes.CDLL(None).malloc_stats()  # one "Arena N:" block per arena, on stderr
"""


def glibc() -> bool:
    return hasattr(ctypes.CDLL(None), "malloc_stats")


def arenas(env: dict[str, str]) -> tuple[str, int]:
    done = subprocess.run(
        [sys.executable, "-c", ARENAS], capture_output=True, text=True, env=env, check=True
    )
    return done.stdout.strip(), done.stderr.count("Arena ")


@pytest.mark.skipif(not glibc(), reason="glibc's malloc only")
def test_the_arenas_are_capped_unless_the_environment_sets_them(monkeypatch):
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_ARENA_MAX"}
    assert arenas(env) == ("True", 2)
    assert arenas(env | {"MALLOC_ARENA_MAX": "3"}) == ("False", 3)
    monkeypatch.setenv("MALLOC_ARENA_MAX", "2")
    assert limit_malloc_arenas() is False


def test_the_daemon_starts_without_what_only_calibration_needs():
    """Importing stationd loads no SciPy and no Pinocchio (some 40 MB and 1-2 s of its start on
    a loaded machine): they are imported on first use by calibration, identification, the
    sphere measurement and the U95 draws."""
    code = "import json, sys, station.daemon.main; print(json.dumps(sorted(sys.modules)))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    roots = {name.split(".")[0] for name in json.loads(done.stdout)}
    assert "station" in roots
    assert not roots & {"scipy", "pinocchio"}
