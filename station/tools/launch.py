"""The whole simulated station as separate processes: router, station-sim, stationd.

Used by `make demo` and the end-to-end tests. The processes are started by module name
(`python -m ...`), so nothing here imports the simulator.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import zenoh

from station.api.keys import StationKeys
from station.zenoh_session import open_session

ROOT = Path(__file__).resolve().parents[2]
# station-sim computes every sensor unit's pixel rays before its cameras serve (1-2 s of CPU per
# unit, four units; 8 s each measured on a machine loaded 15-fold): generous.
SIM_START_TIMEOUT_S = 120.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return cast(int, s.getsockname()[1])  # typeshed: the address is Any


def switch_off_sensor_units(world_toml: Path) -> None:
    """Set `[sensor_units] enabled = false` in the world file (ValueError if it has no such
    switch), leaving the rest of the file as it is."""
    text = world_toml.read_text()
    new, n = re.subn(
        r"^(\[sensor_units\]\n(?:#[^\n]*\n)*)enabled = true$",
        r"\1enabled = false",
        text,
        flags=re.M,
    )
    if n != 1:
        raise ValueError(f"{world_toml}: no `[sensor_units] enabled = true` to switch off")
    world_toml.write_text(new)


class Stack:
    """Processes of one simulated station in `work` (a copy of config/ and its own state)."""

    def __init__(
        self,
        work: Path,
        time_scale: float = 0.005,
        bodies: int = 3,
        sim_args: tuple[str, ...] = (),
        sensor_units: bool = True,
    ) -> None:
        """`sim_args`: extra station-sim options (e.g. `--no-ack`); `sensor_units` False: the
        world's per-unit sensor truth switched off (every sensor its nominal file, so that a
        global calibration needs no sensor calibration first: for tests of plumbing)."""
        self.work = work
        self.sim_args = sim_args
        shutil.copytree(ROOT / "config", work / "config", dirs_exist_ok=True)
        if not sensor_units:
            switch_off_sensor_units(work / "config" / "sim" / "world.toml")
        self.config = work / "config" / "station.toml"
        self.keys = StationKeys(tomllib.loads(self.config.read_text())["station"]["id"])
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.time_scale, self.bodies = time_scale, bodies
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.env = dict(os.environ, PYTHONPATH=str(ROOT))
        self.session: zenoh.Session | None = None

    def _spawn(self, name: str, args: list[str]) -> None:
        log = open(self.work / f"{name}.log", "w")  # noqa: SIM115 - closed with the process
        self.procs[name] = subprocess.Popen(
            [sys.executable, *args], env=self.env, stdout=log, stderr=subprocess.STDOUT
        )

    def start(self) -> None:
        self.start_router()
        self.start_sim()
        self.start_daemon()

    def start_router(self) -> None:
        """Start the router (again after `kill("router")`: on the same endpoint) and wait
        until it listens."""
        self._spawn("router", ["-m", "station.tools.router", "--listen", self.endpoint])
        host, port = self.endpoint.removeprefix("tcp/").rsplit(":", 1)

        def listening() -> bool:
            try:
                socket.create_connection((host, int(port)), timeout=0.5).close()
            except OSError:
                return False
            return True

        self._wait(listening, 20, "zenoh router")

    def start_sim(self) -> None:
        """Start station-sim and wait until it has (re)written its endpoints file."""
        endpoints = self.work / "var" / "sim1" / "endpoints.json"
        before = endpoints.stat().st_mtime_ns if endpoints.exists() else None
        self._spawn(
            "sim",
            [
                "-m",
                "sim_devices.station_sim",
                "--config",
                str(self.work / "config" / "sim" / "world.toml"),
                "--connect",
                self.endpoint,
                "--time-scale",
                str(self.time_scale),
                "--bodies",
                str(self.bodies),
                *self.sim_args,
            ],
        )
        self._wait(
            lambda: endpoints.exists() and endpoints.stat().st_mtime_ns != before,
            SIM_START_TIMEOUT_S,
            "station-sim endpoints",
        )

    def start_daemon(self) -> None:
        self._spawn(
            "stationd",
            ["-m", "station.daemon.main", "--config", str(self.config), "--connect", self.endpoint],
        )
        if self.session is None:
            self.session = open_session(connect=[self.endpoint])
        self._wait(lambda: self.query("status", timeout=1.0) is not None, 30, "stationd status")

    def _wait(self, ready: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if ready():
                return
            for name, proc in self.procs.items():
                if proc.poll() is not None:
                    raise RuntimeError(f"{name} exited: {(self.work / f'{name}.log').read_text()}")
            time.sleep(0.1)
        raise TimeoutError(f"{what} not ready within {timeout_s} s")

    def query(
        self,
        command: str,
        payload: Any = None,
        timeout: float = 5.0,
        raw: bytes | str | None = None,
    ) -> dict[str, Any] | None:
        body = raw if raw is not None else json.dumps(payload or {})
        key = self.keys.command(command)
        for reply in self.session.get(key, payload=body, timeout=timeout):  # type: ignore[union-attr]  # after start()
            if reply.ok is not None:
                return cast(dict[str, Any], json.loads(reply.ok.payload.to_string()))
        return None

    def history(self, kind: str, selector: str = "**") -> list[tuple[str, dict[str, Any]]]:
        return [
            (str(r.ok.key_expr), json.loads(r.ok.payload.to_string()))
            for r in self.session.get(self.keys.history(kind, selector), timeout=5.0)  # type: ignore[union-attr]  # after start()
            if r.ok is not None
        ]

    def wait_state(self, state: str, timeout_s: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            status = self.query("status", timeout=2.0)
            if status and status["state"] == state:
                return status
            time.sleep(0.05)
        raise TimeoutError(f"state {state} not reached within {timeout_s} s: {status}")

    def kill_daemon(self) -> None:
        self.kill("stationd")

    def kill(self, name: str) -> None:
        """SIGKILL one of the processes (a crash) and wait for it."""
        self.procs[name].send_signal(signal.SIGKILL)
        self.procs[name].wait(10)

    def stop(self) -> None:
        if self.session is not None:
            self.session.close()
        for name in ("stationd", "sim", "router"):
            proc = self.procs.get(name)
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(15)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(5)
