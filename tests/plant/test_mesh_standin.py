"""The plant on loopback with the real parts: plant router, three station routers, the
collector process and PostgreSQL; stand-in stations publish (station.plant.standin).

Every result a station made is in PostgreSQL exactly once, also after the collector and one
station router were killed mid-run (the backfill from the station's history covers the gap),
after a re-delivery, and with bad input on the bus, which is quarantined. The restart test runs
the router-to-router links on mutual TLS with the shipped configs (station.plant.mesh.MeshTls:
access control at each station router, the plant router logged in as `plant`); the others on
plain TCP.
"""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Iterator
from pathlib import Path

import psycopg
import pytest

from station.features import load_features
from station.plant.mesh import Mesh, MeshTls
from station.plant.standin import StandInStation
from station.zenoh_session import open_session
from tests.plant.conftest import TIMEOUT_S, wait_until
from tests.security.tls_certs import make_ca, make_cert

ROOT = Path(__file__).resolve().parents[2]
STATIONS = ("framing", "sides", "closures")


def stored(dsn: str) -> list[str]:
    with psycopg.connect(dsn) as conn:
        return [r for (r,) in conn.execute("SELECT result_id FROM result").fetchall()]


def one(dsn: str, sql: str, *args):
    with psycopg.connect(dsn) as conn:
        return conn.execute(sql, args).fetchone()


def running_plant(mesh: Mesh) -> Iterator[tuple[Mesh, dict[str, StandInStation]]]:
    sessions, stations = [], {}
    try:
        if mesh.tls is None:
            mesh.start_plant_router()
        features = load_features(ROOT / "config" / "features.toml")
        for i, sid in enumerate(STATIONS):
            endpoint = mesh.start_station_router(sid)
            sessions.append(
                open_session(connect=[endpoint], credentials_file=mesh.station_credentials())
            )
            stations[sid] = StandInStation(sessions[-1], sid, features, seed=i)
        if mesh.tls is not None:  # it connects out to the station routers' TLS listeners
            mesh.start_plant_router()
        yield mesh, stations
    finally:
        for s in stations.values():
            s.close()
        for s in sessions:
            s.close()
        mesh.stop()


@pytest.fixture
def plant(tmp_path, dsn):
    yield from running_plant(Mesh(tmp_path, start_timeout_s=TIMEOUT_S))


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    """A throwaway plant CA, the station routers' certificate and the plant router's."""
    if shutil.which("openssl") is None:
        pytest.skip("no openssl here")
    tls = tmp_path_factory.mktemp("plant-certs")
    ca = make_ca(tls, "ca")
    make_cert(tls, ca, "router", "station-router")
    make_cert(tls, ca, "plant-router", "plant-router")
    return tls


@pytest.fixture
def tls_plant(tmp_path, dsn, certs):
    yield from running_plant(Mesh(tmp_path, TIMEOUT_S, MeshTls(certs, STATIONS)))


def publish_round(stations: dict[str, StandInStation]) -> None:
    for s in stations.values():
        s.publish(s.make_result())


def made(stations: dict[str, StandInStation]) -> set[str]:
    return {r["result_id"] for s in stations.values() for r in s.results}


def test_every_result_once_across_collector_and_router_restarts(tls_plant, dsn):
    mesh, stations = tls_plant
    publish_round(stations)  # before the collector runs: only the backfill at start brings it
    mesh.start_collector(dsn)
    for s in stations.values():
        s.publish_calibrations()
    for _ in range(3):
        publish_round(stations)
    wait_until(lambda: set(stored(dsn)) == made(stations), "the first 12 results")

    mesh.kill("collector")
    for _ in range(2):
        publish_round(stations)  # nobody collects these live
    mesh.start_collector(dsn)
    wait_until(lambda: set(stored(dsn)) == made(stations), "backfill after the collector restart")

    mesh.kill("router-sides")  # the station keeps working, its results go nowhere
    for _ in range(3):
        publish_round(stations)
    mesh.start_station_router("sides")  # the stand-in's client session reconnects to it
    wait_until(lambda: set(stored(dsn)) == made(stations), "backfill after the router restart")

    again = stations["closures"].results[-1]
    stations["closures"].publish(again)  # a re-delivery (outbox after a crash)
    publish_round(stations)
    wait_until(lambda: set(stored(dsn)) == made(stations), "the last round")
    ids = stored(dsn)
    assert len(ids) == len(set(ids)) == len(made(stations)) == 3 * 10
    (features,) = one(dsn, "SELECT count(*) FROM result_feature")
    assert features == 30 * len(stations["framing"].features.features)
    (live, backfill) = one(
        dsn,
        "SELECT count(*) FILTER (WHERE source = 'live'), "
        "count(*) FILTER (WHERE source = 'backfill') FROM result",
    )
    assert backfill >= 3 + 3 * 2 + 3  # the rounds no live subscriber saw
    assert live + backfill == 30
    (cals,) = one(dsn, "SELECT count(*) FROM calibration WHERE last_published IS NOT NULL")
    assert cals == 3 * 4
    assert "Traceback" not in mesh.log("collector")
    assert "tls/127.0.0.1" in mesh.log("plant-router")  # the links it made


def test_bad_input_is_quarantined_and_the_collector_lives(plant, dsn):
    mesh, stations = plant
    mesh.start_collector(dsn)
    s = stations["framing"]
    wait_until(s.collected, "the collector's subscription at the station")  # not in history
    # the live path end to end first: a matching subscriber at the station router does not yet
    # mean the whole route through the plant router is up (a result put earlier is not in the
    # history, so nothing would bring it back); put again until stored, stored once
    first = s.make_result()
    wait_until(lambda: s.publish(first) or stored(dsn) == [first["result_id"]], "a first result")
    good = s.make_result()
    bad = {
        "station/framing/results/B1": b"{not json",
        "station/framing/results/B2": json.dumps({**good, "schema": 2, "body_id": "B2"}).encode(),
        "station/framing/results/B3": json.dumps(
            {k: v for k, v in good.items() if k != "verdict"} | {"body_id": "B3"}
        ).encode(),
        "station/framing/results/B4": json.dumps(good).encode(),  # key and payload disagree
        "station/framing/calibration/r1": json.dumps({"schema": 1, "robot": "r1"}).encode(),
    }
    for key, payload in bad.items():
        s.session.put(key, payload)
    s.publish(good)
    wanted = sorted([first["result_id"], good["result_id"]])
    wait_until(lambda: sorted(stored(dsn)) == wanted, "the good result")
    rows = wait_until(
        lambda: (
            (
                psycopg.connect(dsn)
                .execute("SELECT zenoh_key, reason, payload FROM quarantine")
                .fetchall()
            )
            if one(dsn, "SELECT count(*) FROM quarantine")[0] == len(bad)
            else None
        ),
        "five quarantined samples",
    )
    reasons = {key: reason for key, reason, _ in rows}
    assert "payload is not JSON" in reasons["station/framing/results/B1"]
    assert (
        "payload.schema: the plant reads schema 1, got 2" in reasons["station/framing/results/B2"]
    )
    assert "payload.verdict: Field required" in reasons["station/framing/results/B3"]
    assert "the key says 'B4'" in reasons["station/framing/results/B4"]
    assert "payload.calibration: Field required" in reasons["station/framing/calibration/r1"]
    assert {bytes(p) for _, _, p in rows} == set(bad.values())
    s.publish(s.make_result())  # still collecting
    wait_until(lambda: len(stored(dsn)) == 3, "a result after the bad input")
    assert mesh.procs["collector"].poll() is None


def test_plant_history_queries(plant, dsn):
    mesh, stations = plant
    mesh.start_collector(dsn)
    for _ in range(2):
        publish_round(stations)
    wait_until(lambda: len(stored(dsn)) == 6, "six results")
    client = open_session(connect=[mesh.plant_endpoint])
    try:

        def get(selector: str) -> dict[str, dict]:
            out = {}
            for reply in client.get(selector, timeout=TIMEOUT_S / 4):
                assert reply.ok is not None, reply.err.payload.to_string()
                out[str(reply.ok.key_expr)] = json.loads(reply.ok.payload.to_string())
            return out

        sides = stations["sides"].results
        got = get("plant/history/results/sides/**")
        assert set(got) == {
            f"plant/history/results/sides/{r['body_id']}/{r['result_id']}" for r in sides
        }
        body = sides[0]["body_id"]
        ((_, result),) = get(f"plant/history/results/*/{body}/**").items()
        assert result["result_id"] == sides[0]["result_id"]
        assert result["schema"] == 1
        assert len(get("plant/history/results/**?limit=4")) == 4
        stations_reply = get("plant/history/stations/**")
        assert {v["station"]: v["results"] for v in stations_reply.values()} == dict.fromkeys(
            STATIONS, 2
        )
        ((_, dev),) = get("plant/history/deviations/framing/F001").items()
        assert dev["n_results"] == 2
        assert dev["station_id"] == "framing"
        errors = [
            r.err.payload.to_string()
            for r in client.get("plant/history/results/**?limit=x", timeout=TIMEOUT_S / 4)
            if r.err is not None
        ]
        assert errors
        assert "parameter limit" in errors[0]
    finally:
        client.close()


def test_a_plant_router_restart_is_backfilled(plant, dsn):
    """The plant router goes down: station routers and the collector reconnect to it by
    themselves (connect retry of config/zenoh/plant/), and the stations' tokens reappearing
    make the collector backfill what was published meanwhile."""
    mesh, stations = plant
    mesh.start_collector(dsn)
    publish_round(stations)
    wait_until(lambda: set(stored(dsn)) == made(stations), "the first round")
    mesh.kill("plant-router")
    for _ in range(2):
        publish_round(stations)
    mesh.start_plant_router()  # same port
    wait_until(lambda: set(stored(dsn)) == made(stations), "backfill after the plant router")
    publish_round(stations)
    wait_until(lambda: set(stored(dsn)) == made(stations), "live again")
    assert len(stored(dsn)) == 12


def test_reconcile_fetches_a_result_whose_publication_was_lost(plant, dsn):
    mesh, stations = plant
    mesh.start_collector(dsn, "--reconcile-s", "1")
    s = stations["sides"]
    wait_until(s.collected, "the collector's subscription")
    wait_until(
        lambda: "station sides: 4 history records" in mesh.log("collector"), "start backfill"
    )
    lost = s.make_result()  # stored at the station, never published (a dropped sample)
    wait_until(lambda: stored(dsn) == [lost["result_id"]], "the periodic backfill")


def test_an_outage_longer_than_a_history_page_is_paged_back(plant, dsn):
    """35 results made while the collector was down, history pages of 10: the backfill pages
    back (`?limit=10;before=<id>`) until a page holds nothing new, and stores every one."""
    mesh, stations = plant
    s = stations["sides"]
    for _ in range(3):
        s.publish(s.make_result())  # before the collector: its start backfill brings them
    mesh.start_collector(dsn, "--backfill-page", "10")
    wait_until(lambda: set(stored(dsn)) == made(stations), "the first 3 results")
    mesh.kill("collector")
    for _ in range(35):
        s.publish(s.make_result())  # nobody collects these live
    mesh.start_collector(dsn, "--backfill-page", "10")
    wait_until(lambda: set(stored(dsn)) == made(stations), "all 38 after the backfill")
    assert len(stored(dsn)) == 38
    (backfill,) = one(dsn, "SELECT count(*) FROM result WHERE source = 'backfill'")
    assert backfill == 38
    queued = [
        int(n) for n in re.findall(r"station sides: (\d+) history records", mesh.log("collector"))
    ]
    assert queued[-1] == 35 + 4  # each result once (pages do not overlap), the calibrations
    assert "Traceback" not in mesh.log("collector")


def test_a_result_missed_on_the_bus_is_backfilled_when_the_next_cycle_arrives(plant, dsn):
    """No periodic backfill: the cycle number that jumps (a put dropped before it reached the
    collector) makes the collector backfill the station."""
    mesh, stations = plant
    mesh.start_collector(dsn)
    s = stations["sides"]
    wait_until(s.collected, "the collector's subscription")
    first = s.make_result()  # the live path end to end first (see the bad input test)
    wait_until(lambda: s.publish(first) or stored(dsn) == [first["result_id"]], "a first result")
    lost = s.make_result()  # stored at the station, never published (a dropped sample)
    after = s.make_result()
    s.publish(after)
    wanted = {first["result_id"], lost["result_id"], after["result_id"]}
    wait_until(lambda: set(stored(dsn)) == wanted, "the missed cycle")
    assert "sides: cycle 2 and maybe others missed on the bus" in mesh.log("collector")
    (backfill,) = one(dsn, "SELECT source FROM result WHERE result_id = %s", lost["result_id"])
    assert backfill == "backfill"


def test_a_result_missed_deeper_than_a_history_page_is_paged_back_to(plant, dsn):
    """The missed cycle ends up 15 results behind the newest, history pages hold 10: found
    whether the backfill starts before the newest page is committed or after (the paging
    rule itself: tests/plant/test_backfill_pages.py)."""
    mesh, stations = plant
    mesh.start_collector(dsn, "--backfill-page", "10")
    s = stations["sides"]
    wait_until(s.collected, "the collector's subscription")
    first = s.make_result()
    wait_until(lambda: s.publish(first) or stored(dsn) == [first["result_id"]], "a first result")
    lost = s.make_result()  # never published
    later = [s.make_result() for _ in range(15)]
    for r in later:
        s.publish(r)
    wanted = {r["result_id"] for r in [first, lost, *later]}
    wait_until(lambda: set(stored(dsn)) == wanted, "the missed cycle, two pages back")
    assert "sides: cycle 2 and maybe others missed on the bus" in mesh.log("collector")
