"""The plant link over mutual TLS with the station's access control, on real routers.

A station router from config/zenoh/router-plant.json5 (user/password dictionary, ACL, a TLS
listener) and a plant router from config/zenoh/plant/plant-router-tls.json5 that connects to it
over TLS with a certificate of CN `plant-router` and logs in as `plant` (throwaway certificates
and credentials). A client of the plant router (as the collector is) receives the station's
results and calibrations, sees its liveliness token and gets its history through the link; it
cannot command the station, and a link with a certificate of another CN gets no rights.
"""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import zenoh

from station.api.keys import StationKeys
from station.tools.credentials import write_credentials
from station.zenoh_session import open_session
from tests.plant.conftest import TIMEOUT_S, wait_until
from tests.security.conftest import Router, free_port
from tests.security.tls_certs import make_ca, make_cert

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="no openssl here")

ROOT = Path(__file__).resolve().parents[2]
ZENOH = ROOT / "config" / "zenoh"
LAYOUT = "/etc/stationd/zenoh/tls/"
KEYS = StationKeys("sim1")
JSON = zenoh.Encoding.APPLICATION_JSON


def with_layout(src: Path, dst: Path, tls_dir: Path) -> Path:
    dst.write_text(src.read_text().replace(LAYOUT, f"{tls_dir}/"))
    return dst


class PlantRouter:
    """`python -m station.plant.router` from plant-router-tls.json5, connected to `station`."""

    def __init__(self, work: Path, tls_dir: Path, station_tls: str, credentials: Path) -> None:
        work.mkdir()
        self.creds = work / "credentials"
        write_credentials(self.creds, ["collector"])
        config = with_layout(ZENOH / "plant" / "plant-router-tls.json5", work / "r.json5", tls_dir)
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.log = work / "plant-router.log"
        with open(self.log, "w") as log:
            self.proc = subprocess.Popen(
                [
                    sys.executable, "-m", "station.plant.router", "--config", str(config),
                    "--listen", self.endpoint, "--connect", station_tls,
                    "--credentials", str(credentials),
                    "--dictionary", str(self.creds / "dictionary.txt"),
                ],
                cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
            )  # fmt: skip
        wait_until(self._listening, f"plant router on {self.endpoint}")

    def _listening(self) -> bool:
        if self.proc.poll() is not None:
            raise RuntimeError(f"plant router exited: {self.log.read_text()}")
        with socket.socket() as s:
            return s.connect_ex(("127.0.0.1", int(self.endpoint.rsplit(":", 1)[1]))) == 0

    def client(self) -> zenoh.Session:
        return open_session(connect=[self.endpoint], credentials_file=self.creds / "collector.json")

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(timeout=TIMEOUT_S)


class Daemon:
    """Stand-in for stationd on the station router (principal stationd): history and command
    queryables that record what reaches them, the liveliness token, publications."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self.commands: list[str] = []
        self.history_queries: list[str] = []
        self._lock = threading.Lock()
        self.entities = [
            session.declare_queryable(KEYS.history("results"), self._history, complete=True),
            session.declare_queryable(KEYS.command("measure"), self._command, complete=True),
            session.declare_queryable(KEYS.command("status"), self._command, complete=True),
            session.liveliness().declare_token(KEYS.alive),
        ]

    def _history(self, query: zenoh.Query) -> None:
        with self._lock:
            self.history_queries.append(str(query.selector))
        key = KEYS.history("results", "WSM1/sim1-000001-WSM1")
        query.reply(key, json.dumps({"schema": 1, "result_id": "sim1-000001-WSM1"}), encoding=JSON)

    def _command(self, query: zenoh.Query) -> None:
        with self._lock:
            self.commands.append(str(query.key_expr))
        query.reply(query.key_expr, '{"ok": true}', encoding=JSON)

    def close(self) -> None:
        for e in self.entities:
            e.undeclare()
        self.session.close()


@pytest.fixture(scope="module")
def link(tmp_path_factory):
    work = tmp_path_factory.mktemp("plant-tls")
    tls = work / "tls"
    tls.mkdir()
    ca = make_ca(tls, "ca")
    make_cert(tls, ca, "router", "station-router")
    make_cert(tls, ca, "plant-router", "plant-router")
    station_tls = f"tls/127.0.0.1:{free_port()}"
    (work / "station").mkdir()
    config = with_layout(ZENOH / "router-plant.json5", work / "station.json5", tls)
    station = Router(work / "station", config=config, extra=["--listen", station_tls])
    daemon = Daemon(station.client("stationd"))
    plant = PlantRouter(work / "plant", tls, station_tls, station.file("plant"))
    try:
        yield station, daemon, plant, work, station_tls
    finally:
        plant.stop()
        daemon.close()
        station.stop()


def test_the_plant_reads_results_and_history_through_the_tls_link(link):
    _, daemon, plant, _, _ = link
    client = plant.client()
    got: list[tuple[str, str]] = []
    try:
        subs = [
            client.declare_subscriber(
                k, lambda s: got.append((str(s.key_expr), s.payload.to_string()))
            )
            for k in (KEYS.results("**"), KEYS.calibration("**"))
        ]
        # the token crosses the link (it also says the link is up and authenticated)
        wait_until(
            lambda: list(client.liveliness().get(KEYS.alive, timeout=1.0)), "the daemon's token"
        )

        def history():
            return [r.ok for r in client.get(KEYS.history("results"), timeout=2.0) if r.ok]

        replies = wait_until(history, "a history reply relayed through the link")
        assert [str(s.key_expr) for s in replies] == [
            KEYS.history("results", "WSM1/sim1-000001-WSM1")
        ]

        def published() -> bool:
            daemon.session.put(KEYS.results("WSM1"), '{"schema": 1}', encoding=JSON)
            daemon.session.put(KEYS.calibration("r1"), '{"schema": 1}', encoding=JSON)
            keys = {k for k, _ in got}
            return {KEYS.results("WSM1"), KEYS.calibration("r1")} <= keys

        wait_until(published, "a result and a calibration through the link")
        for s in subs:
            s.undeclare()
    finally:
        client.close()


def test_the_plant_cannot_command_the_station(link):
    _, daemon, plant, _, _ = link
    client = plant.client()
    try:
        wait_until(
            lambda: [r for r in client.get(KEYS.history("results"), timeout=2.0) if r.ok],
            "the link",
        )
        for name in ("measure", "status"):
            replies = list(client.get(KEYS.command(name), payload="{}", timeout=2.0))
            assert replies == [], name
        client.put(KEYS.command("measure"), "{}")
        # a history query after them: it is answered, so the commands would have been by now
        wait_until(
            lambda: [r for r in client.get(KEYS.history("results"), timeout=2.0) if r.ok],
            "history after the commands",
        )
        assert daemon.commands == []
    finally:
        client.close()


def test_a_link_with_another_certificate_name_gets_nothing(link):
    """User `plant` with a certificate of the same CA whose CN is not plant-router: the
    subject needs both, so the station's default deny applies to everything."""
    station, daemon, _, work, station_tls = link
    tls = work / "tls-other"
    tls.mkdir()
    for name in ("ca.pem", "ca.key"):
        shutil.copy(work / "tls" / name, tls / name)
    make_cert(tls, (tls / "ca.pem", tls / "ca.key"), "plant-router", "line-gateway")
    other = PlantRouter(work / "other", tls, station_tls, station.file("plant"))
    client = other.client()
    try:
        before = len(daemon.history_queries)
        assert [r for r in client.get(KEYS.history("results"), timeout=TIMEOUT_S / 10)] == []
        assert list(client.liveliness().get(KEYS.alive, timeout=2.0)) == []
        assert len(daemon.history_queries) == before
    finally:
        client.close()
        other.stop()
