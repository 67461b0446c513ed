"""A plant mesh on loopback as processes: plant router, station routers, plant collector.

Used by the plant tests and `bench/bench_plant.py`. Each process is started by module name
with a config of `config/zenoh/plant/` and free loopback ports that replace the file's
endpoints; its output goes to `<work>/<name>.log`.

Plain TCP by default: each station router (`station-router.json5`) connects to the plant
router. With `MeshTls` the router-to-router links run over mutual TLS as in a plant
(docs/plant.md, "Credentials and TLS"): each station router runs the shipped
`config/zenoh/router-plant.json5` (user/password, access control, a TLS listener), the plant
router `plant-router-tls.json5`, connecting out to every station's TLS listener with the
certificate of CN `plant-router` and logging in as `plant`; the configs' certificate paths
point at `MeshTls.certs`, and throwaway credentials are written under `<work>`. The station's
own clients then log in as `stationd` (`station_credentials`), the collector as `collector`.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import cast

from station.tools.credentials import write_credentials
from station.zenoh_session import CREDENTIALS_ENV

ROOT = Path(__file__).resolve().parents[2]
PLANT_CONFIG = ROOT / "config" / "zenoh" / "plant"
STATION_TLS_CONFIG = ROOT / "config" / "zenoh" / "router-plant.json5"
CERT_LAYOUT = "/etc/stationd/zenoh/tls/"  # where the shipped TLS configs look for PEM files


@dataclass(frozen=True)
class MeshTls:
    """Mutual TLS between the routers. `certs` holds the PEM files the shipped configs name:
    ca.pem, router.pem/.key (every station router; SAN 127.0.0.1) and plant-router.pem/.key
    (CN plant-router); `stations`: every station id of the mesh (the plant router connects
    out to each)."""

    certs: Path
    stations: tuple[str, ...]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return cast(int, s.getsockname()[1])  # typeshed: the address is Any


def port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def wait_for(ready: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if ready():
            return
        time.sleep(0.05)
    raise TimeoutError(f"{what} not ready within {timeout_s} s")


class Mesh:
    """Processes of one plant mesh in `work` (see the module docstring)."""

    def __init__(
        self, work: Path, start_timeout_s: float = 30.0, tls: MeshTls | None = None
    ) -> None:
        self.work = work
        self.timeout = start_timeout_s
        self.env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.plant_port = free_port()
        self.station_ports: dict[str, int] = {}
        self.tls = tls
        self.tls_ports: dict[str, int] = {}
        if tls is not None:
            self.tls_ports = {sid: free_port() for sid in tls.stations}
            self.station_ports = {sid: free_port() for sid in tls.stations}
            write_credentials(self.work / "station-credentials")  # stationd, plant, ...
            write_credentials(self.work / "plant-credentials", ["collector"])
            for src in (STATION_TLS_CONFIG, PLANT_CONFIG / "plant-router-tls.json5"):
                text = src.read_text().replace(CERT_LAYOUT, f"{tls.certs}/")
                (self.work / src.name).write_text(text)

    @property
    def plant_endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.plant_port}"

    def station_endpoint(self, name: str) -> str:
        return f"tcp/127.0.0.1:{self.station_ports[name]}"

    def station_credentials(self, principal: str = "stationd") -> Path | None:
        """The credentials file of a client of a station router (None without TLS)."""
        return None if self.tls is None else self.work / "station-credentials" / f"{principal}.json"

    def plant_credentials(self) -> Path | None:
        """The credentials file of a client of the plant router (None without TLS)."""
        return None if self.tls is None else self.work / "plant-credentials" / "collector.json"

    def log(self, name: str) -> str:
        path = self.work / f"{name}.log"
        return path.read_text() if path.exists() else ""

    def spawn(self, name: str, args: list[str], env: dict[str, str] | None = None) -> None:
        """Start `python ARGS` as process `name` (output to <work>/<name>.log); `env` is added
        to the mesh's environment."""
        log = open(self.work / f"{name}.log", "a")  # noqa: SIM115 - closed with the process
        self.procs[name] = subprocess.Popen(
            [sys.executable, *args],
            env=self.env | (env or {}),
            stdout=log,
            stderr=subprocess.STDOUT,
        )

    def _check_alive(self, name: str) -> bool:
        if self.procs[name].poll() is not None:
            raise RuntimeError(f"{name} exited: {self.log(name)}")
        return True

    def start_plant_router(self) -> None:
        args = ["-m", "station.plant.router", "--listen", self.plant_endpoint]
        if self.tls is None:
            args += ["--config", str(PLANT_CONFIG / "plant-router.json5")]
        else:
            args += ["--config", str(self.work / "plant-router-tls.json5")]
            for port in self.tls_ports.values():
                args += ["--connect", f"tls/127.0.0.1:{port}"]
            args += ["--credentials", str(self.work / "station-credentials" / "plant.json")]
            args += ["--dictionary", str(self.work / "plant-credentials" / "dictionary.txt")]
        self.spawn("plant-router", args)
        wait_for(
            lambda: self._check_alive("plant-router") and port_open(self.plant_port),
            self.timeout,
            "plant router",
        )

    def start_station_router(self, station: str) -> str:
        """Start (or restart, on the same port) the router of `station`; its endpoint."""
        port = self.station_ports.setdefault(station, free_port())
        name = f"router-{station}"
        args = ["-m", "station.plant.router", "--listen", f"tcp/127.0.0.1:{port}"]
        if self.tls is None:
            args += ["--config", str(PLANT_CONFIG / "station-router.json5")]
            args += ["--connect", self.plant_endpoint]
        else:  # the plant router connects to its TLS listener
            args += ["--config", str(self.work / STATION_TLS_CONFIG.name)]
            args += ["--listen", f"tls/127.0.0.1:{self.tls_ports[station]}"]
            args += ["--dictionary", str(self.work / "station-credentials" / "dictionary.txt")]
        self.spawn(name, args)
        wait_for(lambda: self._check_alive(name) and port_open(port), self.timeout, name)
        return self.station_endpoint(station)

    def start_collector(self, dsn: str, *extra: str) -> None:
        """Start plant-collector and wait until it says it is ready."""
        before = self.log("collector").count("plant-collector ready")
        self.spawn(
            "collector",
            [
                "-m",
                "station.plant.main",
                "--dsn",
                dsn,
                "--zenoh-config",
                str(PLANT_CONFIG / "collector.json5"),
                "--connect",
                self.plant_endpoint,
                *extra,
            ],
            env=({} if self.tls is None else {CREDENTIALS_ENV: str(self.plant_credentials())}),
        )
        wait_for(
            lambda: (
                self._check_alive("collector")
                and self.log("collector").count("plant-collector ready") > before
            ),
            self.timeout,
            "plant-collector",
        )

    def kill(self, name: str) -> None:
        """SIGKILL one process (a crash, or a pulled cable for a router) and wait for it."""
        self.procs[name].send_signal(signal.SIGKILL)
        self.procs[name].wait(10)

    def stop(self) -> None:
        """SIGTERM everything, collector first; SIGKILL what does not stop in 15 s."""
        order = sorted(self.procs, key=lambda n: (n != "collector", n == "plant-router"))
        for name in order:
            proc = self.procs[name]
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for name in order:
            proc = self.procs[name]
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                print(f"mesh: {name} did not stop on SIGTERM within 15 s: killed", flush=True)
                proc.kill()
                proc.wait(5)
