"""Plant scale: stations on a Zenoh router mesh into PostgreSQL, measured as N grows.

Run: .venv/bin/python -m bench.bench_plant [--stations 1,3,10,30] [--steady-min 1]
     [--burst 50] [--burst-total 300] [--writers 2] [--block] [--json PATH]

Per N: a plant router and N station routers (processes, config/zenoh/plant/), N stand-in
stations in this process (station.plant.standin: realistic schema-1 results, 69 features, each
its own client session to its station router), a throwaway PostgreSQL cluster (Debian's
server, unix socket, fsync on) and two pipelines, one after the other, on the same routers:

- collector: the `plant-collector` process (client of the plant router). Latency = publish
  (just before `put`) to the result's row committed, as seen by a LISTEN on `plant_result`
  (NOTIFY at commit, migration 0003) in this process;
- zenoh_baseline: a bare zenoh-python subscriber process on the plant router
  (`station/*/results/**`: takes each payload's bytes, no parsing). Latency = publish to the
  sample's arrival there.

Both pipelines get the same offered load from the same publishers: every result and its JSON
bytes are made before the clock starts (a station's own CPU is not the plant's), then put.

Modes: steady — every station publishes one body per minute, the stations' phases spread over
the minute, for --steady-min minutes (N × steady_min results); burst — every station
publishes max(--burst, --burst-total / N) results back to back (interleaved). Burst rates:
`rate_per_s` = results / (last arrival − first publish), the whole burst with the pipeline's
start-up; `sustained_per_s` = results after the first / (last arrival − first arrival), the
rate once rows are coming (for the collector: rows committed); `publish_per_s` = what the
publishers offered (results / publish span): a pipeline whose rate is near it is held by the
publishers, not by itself. Both clocks are CLOCK_REALTIME of this machine (time.time()). Keys
per N and mode: `n{N}_{mode}_{pipeline}_{rate_per_s|sustained_per_s|publish_per_s|
latency_median_ms|latency_p99_ms|lost}`, CPU per result (burst) or share of a core (steady) of
the collector or bare subscriber (`..._cpu_ms_per_result`, `..._cpu_fraction`), of all routers
(`..._routers_cpu_...`) and of the PostgreSQL server processes (`..._postgres_cpu_...`), and the
rows in PostgreSQL against the results published (`..._stored_once`) and how many of them came
by a backfill rather than live (`..._backfilled`), and the samples one
transaction of the collector took over its run (steady and burst; its counters at stop:
`..._collector_results_per_transaction`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import psycopg

from bench.common import machine
from station.api.keys import StationKeys
from station.features import load_features
from station.plant.mesh import Mesh, wait_for
from station.plant.pgtemp import TempCluster
from station.plant.standin import StandInStation, encode
from station.zenoh_session import open_session

ROOT = Path(__file__).resolve().parents[1]

CLK_TCK = os.sysconf("SC_CLK_TCK")
TIMEOUT_S = 120.0


def cpu_s(pid: int) -> float:
    """User + system CPU time of a process so far (s)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def postgres_cpu_s(pg: TempCluster) -> float:
    """CPU time (s) of the cluster's server: the postmaster, its children that exited (reaped:
    its cutime/cstime) and those that run."""
    postmaster = int((pg.data / "postmaster.pid").read_text().split()[0])
    total = 0
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:  # exited meanwhile
            continue
        pid, ppid = int(entry.name), int(fields[1])
        if pid == postmaster:
            total += sum(int(v) for v in fields[11:15])
        elif ppid == postmaster:
            total += int(fields[11]) + int(fields[12])
    return total / CLK_TCK


def percentile(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, max(0, round(q * (len(s) - 1))))]


# --- the bare baseline subscriber (its own process) ---------------------------------------------


def sink_main(endpoint: str, out: str) -> None:
    arrivals: list[tuple[str, float]] = []
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    received = [0]  # payload bytes taken into Python, as any consumer of the results must

    def on_sample(sample: Any) -> None:
        received[0] += len(sample.payload.to_bytes())
        arrivals.append((str(sample.key_expr), time.time()))

    session = open_session(connect=[endpoint])
    sub = session.declare_subscriber(StationKeys("*").results("**"), on_sample)
    print("sink ready", flush=True)
    count = Path(out + ".count")
    while not stop.wait(0.25):  # how many so far, for the bench to wait on
        count.write_text(str(len(arrivals)))
    sub.undeclare()
    session.close()
    print(f"sink: {len(arrivals)} samples, {received[0]} payload bytes", flush=True)
    Path(out).write_text(json.dumps(arrivals))


# --- one measurement ----------------------------------------------------------------------------


class Listener:
    """LISTEN plant_result: commit time (time.time()) per result_id, on a thread."""

    def __init__(self, dsn: str) -> None:
        self.conn = psycopg.connect(dsn, autocommit=True)
        self.conn.execute("LISTEN plant_result")
        self.seen: dict[str, float] = {}
        self._stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self._stop:
            for n in self.conn.notifies(timeout=0.5):
                self.seen.setdefault(n.payload, time.time())

    def close(self) -> None:
        self._stop = True
        self.thread.join(5)
        self.conn.close()


def publish_steady(stations: list[StandInStation], minutes: int) -> dict[str, float]:
    """One body per minute per station, phases spread over the minute; key -> publish time."""
    n = len(stations)
    plan = sorted((k * 60.0 + i * 60.0 / n, i) for i in range(n) for k in range(minutes))
    sent: dict[str, float] = {}
    t0 = time.monotonic()
    for offset, i in plan:
        result = stations[i].make_result()
        payload = encode(result)
        delay = t0 + offset - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        key = StationKeys(stations[i].id).results(result["body_id"])
        sent[f"{key}|{result['result_id']}"] = time.time()
        stations[i].publish(result, payload)
    return sent


def publish_burst(stations: list[StandInStation], per_station: int) -> dict[str, float]:
    """`per_station` results from every station, interleaved, as fast as the puts go."""
    results = [
        [(r, encode(r)) for r in (s.make_result() for _ in range(per_station))] for s in stations
    ]
    sent: dict[str, float] = {}
    for k in range(per_station):
        for s, rs in zip(stations, results, strict=True):
            r, payload = rs[k]
            sent[f"{StationKeys(s.id).results(r['body_id'])}|{r['result_id']}"] = time.time()
            s.publish(r, payload)
    return sent


def cpu_figures(mode: str, cpu: dict[str, float], wall: float, n: int) -> dict[str, float]:
    """CPU s by part ('' the pipeline's own process, 'routers_', 'postgres_'); steady: the share
    of one core used (cpu s / wall s), burst: CPU ms per result."""
    if mode == "steady":
        return {f"{part}cpu_fraction": s / wall for part, s in cpu.items()}
    return {f"{part}cpu_ms_per_result": 1e3 * s / n for part, s in cpu.items()}


def summarise(sent: dict[str, float], arrived: dict[str, float], mode: str) -> dict[str, Any]:
    lat = [1e3 * (arrived[k] - t) for k, t in sent.items() if k in arrived]
    out: dict[str, Any] = {"results": len(sent), "arrived": len(lat), "lost": len(sent) - len(lat)}
    if lat:
        first, last = min(sent.values()), max(arrived[k] for k in sent if k in arrived)
        if mode == "burst":
            out["rate_per_s"] = len(lat) / max(last - first, 1e-6)
            times = sorted(arrived[k] for k in sent if k in arrived)
            out["sustained_per_s"] = (len(times) - 1) / max(times[-1] - times[0], 1e-6)
            out["publish_per_s"] = (len(sent) - 1) / max(max(sent.values()) - first, 1e-6)
        out |= {
            "latency_median_ms": statistics.median(lat),
            "latency_p99_ms": percentile(lat, 0.99),
            "latency_max_ms": max(lat),
        }
    return out


def run_n(
    pg: TempCluster, n: int, steady_min: int, burst: int, work: Path, writers: int, block: bool
) -> list[dict[str, Any]]:
    """Both pipelines on one mesh of N stations; `burst`: results per station; `block`: the
    stations put with congestion control BLOCK."""
    dbname = f"bench_{n}"
    with psycopg.connect(pg.dsn, autocommit=True) as conn:
        conn.execute(f"DROP DATABASE IF EXISTS {dbname}")
        conn.execute(f"CREATE DATABASE {dbname}")
    dsn = pg.dsn.replace(f"dbname={pg.dbname}", f"dbname={dbname}")
    mesh = Mesh(work, start_timeout_s=TIMEOUT_S)
    features = load_features(ROOT / "config" / "features.toml")
    sessions, stations, runs = [], [], []
    try:
        mesh.start_plant_router()
        for i in range(n):
            sid = f"st{i + 1:02d}"
            sessions.append(open_session(connect=[mesh.start_station_router(sid)]))
            stations.append(StandInStation(sessions[-1], sid, features, seed=i, block=block))
        routers = [p.pid for name, p in mesh.procs.items() if "router" in name]
        for pipeline in ("collector", "zenoh_baseline"):
            if pipeline == "collector":
                mesh.start_collector(dsn, "--stats-s", "3600", "--writers", str(writers))
                pid = mesh.procs["collector"].pid
                listener = Listener(dsn)
            else:
                out = work / f"sink-{n}.json"
                log = open(work / f"sink-{n}.log", "w")  # noqa: SIM115 - closed below
                sink = subprocess.Popen(
                    [sys.executable, __file__, "--sink", mesh.plant_endpoint, str(out)],
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    env=dict(os.environ, PYTHONPATH=str(ROOT)),
                )
                pid = sink.pid
                expected = 0
                wait_for(lambda: "sink ready" in (work / f"sink-{n}.log").read_text(), 30, "sink")
            wait_for(lambda: all(s.collected() for s in stations), TIMEOUT_S, "subscriptions")
            for mode in ("steady", "burst"):

                def cpu_now() -> dict[str, float]:
                    return {
                        "": cpu_s(pid),  # noqa: B023 - called within this iteration only
                        "routers_": sum(cpu_s(p) for p in routers),
                        "postgres_": postgres_cpu_s(pg),
                    }

                wall0 = time.monotonic()
                cpu0 = cpu_now()
                print(f"N={n} {pipeline} {mode} ...", flush=True)
                sent = (
                    publish_steady(stations, steady_min)
                    if mode == "steady"
                    else publish_burst(stations, burst)
                )
                if pipeline == "collector":
                    deadline = time.monotonic() + TIMEOUT_S
                    while time.monotonic() < deadline and not all(
                        k.split("|")[1] in listener.seen for k in sent
                    ):
                        time.sleep(0.05)
                    arrived = {
                        k: listener.seen[k.split("|")[1]]
                        for k in sent
                        if k.split("|")[1] in listener.seen
                    }
                else:
                    expected += len(sent)
                    count = work / f"sink-{n}.json.count"
                    deadline = time.monotonic() + TIMEOUT_S
                    while time.monotonic() < deadline and (
                        not count.exists() or int(count.read_text() or 0) < expected
                    ):
                        time.sleep(0.05)
                    arrived = {}
                    mode_keys = sent
                run = {"stations": n, "mode": mode, "pipeline": pipeline}
                cpu1 = cpu_now()
                run |= cpu_figures(
                    mode, {k: cpu1[k] - cpu0[k] for k in cpu0}, time.monotonic() - wall0, len(sent)
                )
                if pipeline == "collector":
                    run |= summarise(sent, arrived, mode)
                    with psycopg.connect(dsn) as conn:
                        ids = [k.split("|")[1] for k in sent]
                        rows, backfilled = conn.execute(
                            "SELECT count(*), count(*) FILTER (WHERE source = 'backfill') "
                            "FROM result WHERE result_id = ANY(%s)",
                            (ids,),
                        ).fetchone()
                    run["stored_once"] = rows == len(sent)
                    run["backfilled"] = backfilled
                else:
                    run["_sent"] = mode_keys
                runs.append(run)
            if pipeline == "collector":
                listener.close()
                mesh.procs["collector"].send_signal(signal.SIGTERM)
                mesh.procs["collector"].wait(60)
                batches = re.findall(r"received=(\d+), .*batches=(\d+)", mesh.log("collector"))
                if batches:  # its counters at stop: how many samples one transaction took
                    received, transactions = (int(v) for v in batches[-1])
                    for run in runs:
                        run["collector_results_per_transaction"] = received / max(transactions, 1)
            else:
                sink.send_signal(signal.SIGTERM)
                sink.wait(60)
                log.close()
                arrivals = dict(reversed(json.loads(out.read_text())))  # first arrival wins
                for run in runs:
                    if run["pipeline"] == "zenoh_baseline":
                        sent = run.pop("_sent")
                        by_key = {k.split("|")[0]: t for k, t in sent.items()}
                        arrived = {k: arrivals[k] for k in by_key if k in arrivals}
                        run |= summarise(by_key, arrived, run["mode"])
    finally:
        for s in stations:
            s.close()
        for s in sessions:
            s.close()
        mesh.stop()
    return runs


def figures(runs: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for r in runs:
        prefix = f"n{r['stations']}_{r['mode']}_{r['pipeline']}"
        for k in (
            "results",
            "lost",
            "rate_per_s",
            "sustained_per_s",
            "publish_per_s",
            "latency_median_ms",
            "latency_p99_ms",
            "cpu_ms_per_result",
            "routers_cpu_ms_per_result",
            "cpu_fraction",
            "routers_cpu_fraction",
            "postgres_cpu_ms_per_result",
            "postgres_cpu_fraction",
            "stored_once",
            "backfilled",
            "collector_results_per_transaction",
        ):
            if k in r:
                out[f"{prefix}_{k}"] = r[k]
    return out


def print_table(runs: list[dict[str, Any]]) -> None:
    """One line per run; CPU: share of a core (steady) or ms per result (burst), the sink's or
    the collector's, and all routers' together."""
    head = f"{'N':>3} {'mode':<6} {'pipeline':<15} {'results':>7} {'lost':>4} {'rate/s':>8} "
    head += f"{'sust./s':>8} {'publ./s':>8} {'median ms':>9} {'p99 ms':>8} {'cpu':>8} "
    head += f"{'routers':>8} {'postgres':>8}"
    print(head)
    print("-" * len(head))
    for r in runs:
        if r["mode"] == "steady":
            cpu, routers, pg = (
                f"{r[f'{part}cpu_fraction']:.1%}" for part in ("", "routers_", "postgres_")
            )
        else:
            cpu, routers, pg = (
                f"{r[f'{part}cpu_ms_per_result']:.1f}ms" for part in ("", "routers_", "postgres_")
            )
        print(
            f"{r['stations']:>3} {r['mode']:<6} {r['pipeline']:<15} {r['results']:>7} "
            f"{r['lost']:>4} {r.get('rate_per_s', float('nan')):>8.1f} "
            f"{r.get('sustained_per_s', float('nan')):>8.1f} "
            f"{r.get('publish_per_s', float('nan')):>8.1f} "
            f"{r.get('latency_median_ms', float('nan')):>9.1f} "
            f"{r.get('latency_p99_ms', float('nan')):>8.1f} {cpu:>8} {routers:>8} {pg:>8}"
        )


def main() -> int:
    if len(sys.argv) == 4 and sys.argv[1] == "--sink":
        sink_main(sys.argv[2], sys.argv[3])
        return 0
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", type=Path, metavar="PATH", help="write the figures as JSON")
    p.add_argument("--stations", default="1,3,10,30", help="N values, comma-separated")
    p.add_argument("--steady-min", type=int, default=1, help="steady mode duration (minutes)")
    p.add_argument("--burst", type=int, default=50, help="results per station in burst mode")
    p.add_argument(
        "--burst-total",
        type=int,
        default=300,
        help="at least this many results per burst in all (more per station when N is small)",
    )
    p.add_argument("--writers", type=int, default=2, help="the collector's --writers")
    p.add_argument(
        "--block",
        action="store_true",
        help="stations put results with congestion control BLOCK (default: Zenoh's DROP)",
    )
    args = p.parse_args()
    ns = [int(v) for v in args.stations.split(",")]
    pg = TempCluster()
    pg.start()
    runs: list[dict[str, Any]] = []
    try:
        with tempfile.TemporaryDirectory(prefix="bench-plant-") as tmp:
            for n in ns:
                work = Path(tmp) / f"n{n}"
                work.mkdir()
                per_station = max(args.burst, math.ceil(args.burst_total / n))
                runs += run_n(pg, n, args.steady_min, per_station, work, args.writers, args.block)
    finally:
        pg.stop()
    print_table(runs)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        command = " ".join([".venv/bin/python -m bench.bench_plant", *sys.argv[1:]])
        payload = {
            "figures": figures(runs),
            "runs": runs,
            "command": command,
            "writers": args.writers,
            "congestion_control": "block" if args.block else "drop",
            "machine": machine(),
            "load_average_1_5_15": os.getloadavg(),
            "date": time.strftime("%Y-%m-%d %H:%M %Z"),
        }
        args.json.write_text(json.dumps(payload, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
