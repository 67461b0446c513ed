"""stationd on the simulated station: command round trip, overhead per posture, latency, memory.

Run: .venv/bin/python -m bench.bench_daemon [--bodies N] [--json PATH]

Router, station-sim and stationd run as separate processes on 127.0.0.1 (station/tools/launch).
Keys:
- start_to_ready_s: stationd spawned until its status query answers (median of 3 starts);
- cmd_roundtrip_median_ms: `cmd/status` queries, median of 300; beside it
  bare_zenoh_roundtrip_median_ms: a bare zenoh-python queryable (its own process, a constant
  reply) through the same Python router, same run, and cmd_to_bare_zenoh_ratio; while the
  first body's cycle runs, cmd_roundtrip_cycle_median_ms (`cmd/status`, the pings below) beside
  bare_zenoh_roundtrip_cycle_median_ms (the bare queryable, pinged in the same loop: the same
  cores, the same router, at the same time) and their cmd_to_bare_zenoh_cycle_ratio;
- overhead_per_posture_median_ms: per posture, what the station adds to the robot's motion and
  the camera's exposure and transfer (joint read, vision, transform, compare), median over all
  postures; overhead_cycle_per_posture_ms: the cycle's wall time minus the slowest robot's motion
  and capture time, per posture of that robot (the station's share incl. scheduling);
  daemon_cpu_per_posture_ms: the CPU time of stationd and its vision worker processes over a
  cycle above their idle load (median over the bodies after the first;
  daemon_cpu_per_posture_first_body_ms: the first, which also answers the pings below)
  (`idle_cpu_cores` below: four CAN joint streams at 250 Hz per axis, heartbeats, polling), per
  posture (what a posture costs the station when it does not
  share two cores with the simulator's renderer);
- result_publish_latency_ms: from the result being complete (its `finished` time) to a
  subscriber receiving it (commit to SQLite first), median over the bodies;
- idle_cpu_cores: stationd's CPU seconds per second (its vision workers' included) while idle
  (median of --idle-windows windows of --idle-window-s, with _min/_max), beside
  idle_joint_vectors_per_s (the joint vectors its four CAN readers completed meanwhile: 1000
  when the sim keeps up with 4 robots at 250 Hz; on a loaded machine it does not, and the CAN
  share of the idle load shrinks with it), rss_idle_mb and rss_anon_idle_mb (as below, idle);
  `--idle-only` stops after these and start_to_ready_s;
- `--pool` measures only the vision pool (station/daemon/vision.py) of processes against one of
  threads, both sized to the cores: four robots' images (--pool-images each) measured in
  parallel, vision_<kind>_pool_wall_per_image_ms and _cpu_per_image_ms (CPU of the bench
  process and its worker processes);
- `--drivers` measures only what two drivers cost the daemon's process per operation, each
  against its sim device in a process of its own (so the CPU time of this process is the
  driver's: asyncio, pymodbus, the kernel's socket work): camera_capture_cpu_ms (a 1280x1024
  frame by `NetworkCamera`), motion_move_cpu_ms and motion_requests_per_move (Modbus requests,
  the heartbeat's included, per `move_to` of `ModbusRobotMotion` between two postures 90 deg
  apart), at the sim robot's time scale 0.01 (the full bench's) and 1.0 (real speed,
  motion_move_cpu_real_ms, motion_requests_per_move_real: --drivers-real-moves moves);
- `--gil N` measures only vision_gil_held_fraction: the same images measured (measure_hole and
  measure_surface_point, cv2 on one thread) by one thread and then shared by N threads; from
  the wall times, the fraction f of the work that holds the GIL (t_N = t_1 (f + (1 - f)/N),
  Amdahl), beside vision_thread_speedup = t_1 / t_N and load_average_1min (the machine's load:
  with other processes on the cores the speedup drops whatever the GIL does);
- loop_cmd_roundtrip_idle_median_ms, loop_cmd_roundtrip_cycle_median_ms / _p95_ms: `cmd/ack`
  queries (refused: no prompt is open), which stationd answers on its event loop (`status` is
  answered on the Zenoh thread), idle (100) and every 20 ms during the first body's cycle;
  beside them cmd_roundtrip_cycle_median_ms, `cmd/status` in the same loop: the difference
  is what the event loop adds (the hop to the loop and the wait for it) while a cycle runs;
  loop_latency_idle_median_ms, loop_latency_cycle_median_ms / _p95_ms: inside stationd, from
  the Zenoh callback of a command answered on the loop to its handler starting there (the
  daemon's STATIOND_LOOP_LATENCY_LOG, station/api/server.py), the same `cmd/ack` queries;
- sim_zone_violations: the times two neighbouring robots were in one shared zone at once during
  the run, by the simulator's own check (`sim/<id>/zones`, sim_devices/zone_watch.py), beside
  sim_zone_stays (the robots' stays in zones it saw); the bench fails when it is not 0;
- rss_mb: stationd's resident memory after the cycles (VmRSS; its vision worker processes'
  together in rss_vision_workers_mb); rss_anon_mb: the part of it that is the process's own
  (RssAnon: heap, stacks), without the file-backed pages of the shared libraries it maps
  (numpy, OpenCV, Pinocchio, zenoh), which are shared with other processes and vary by some
  20 MB with what the page cache holds; rss_growth_mb_per_body: the slope of a straight line
  through stationd's VmRSS after each body but the first (with --bodies 3 or more), what 100
  cycles would add at that rate; rss_first_body_mb: VmRSS after the first body (each body's
  VmRSS is printed to stderr as it ends: `--bodies 100` records the 100-cycle figure).
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from bench.common import parser, report
from station.api.keys import StationKeys
from station.api.server import LATENCY_LOG_ENV
from station.tools.launch import Stack

LATENCY_LOG = "loop-latency.log"  # in the stack's work directory
BASELINE = """
import sys, time, zenoh
from station.zenoh_session import open_session
s = open_session(connect=[sys.argv[1]])
q = s.declare_queryable("bench/baseline", lambda q: q.reply("bench/baseline", b'{"ok": true}'))
print("ready", flush=True)
sys.stdin.read()
q.undeclare()
s.close()
"""


def roundtrips_ms(session, key: str, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        replies = list(session.get(key, payload=b"{}", timeout=5.0))
        out.append(1e3 * (time.perf_counter() - t0))
        assert replies
        assert replies[0].ok is not None
    return out


def ping_during(
    session, keys: StationKeys, stop: threading.Event, out: dict[str, list[float]]
) -> None:
    """`cmd/ack`, `cmd/status` and the bare baseline's round trips (ms) every 20 ms until `stop`
    is set."""
    while not stop.is_set():
        for name in ("ack", "status"):
            out[name] += roundtrips_ms(session, keys.command(name), 1)
        out["bare"] += roundtrips_ms(session, "bench/baseline", 1)
        stop.wait(0.02)


def loop_latencies_ms(stack: Stack, t0: float, t1: float) -> list[float]:
    """stationd's own loop latencies (ms) of `cmd/ack` between epoch times t0 and t1."""
    out = []
    for line in (stack.work / LATENCY_LOG).read_text().splitlines():
        t, name, ms = line.split()
        if name == "ack" and t0 <= float(t) <= t1:
            out.append(float(ms))
    return out


def rss_mb(pid: int, field: str = "VmRSS") -> float:
    """A memory figure of /proc/PID/status in MB (VmRSS, RssAnon, RssFile)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(f"{field}:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f"no {field} in /proc/{pid}/status")


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def joint_vectors(stack: Stack) -> tuple[float, int]:
    """(epoch time of the device health in `status`, joint vectors the daemon's CAN readers had
    completed by then)."""
    for _ in range(3):  # a query can go unanswered on a loaded machine
        status = stack.query("status")
        if status is not None:
            break
    else:
        raise RuntimeError("stationd does not answer status")
    done = sum(
        int(h["extra"]["vectors"])
        for name, h in status["devices"].items()
        if name.startswith("joints_")
    )
    return parse_utc(status["devices_t"]), done


def idle_load(stack: Stack, windows: int, window_s: float) -> dict[str, float]:
    """stationd idle: CPU cores (CPU seconds per second, median of `windows` windows), the joint
    vectors per second it completed meanwhile (4 robots x 250 Hz when the sim keeps up), RSS."""
    pid = stack.procs["stationd"].pid
    cores, rates = [], []
    for _ in range(windows):
        (h0, v0), c0, t0 = joint_vectors(stack), tree_cpu_s(pid), time.perf_counter()
        time.sleep(window_s)
        c1, t1, (h1, v1) = tree_cpu_s(pid), time.perf_counter(), joint_vectors(stack)
        cores.append((c1 - c0) / (t1 - t0))
        rates.append((v1 - v0) / (h1 - h0))
    return {
        "idle_cpu_cores": float(np.median(cores)),
        "idle_cpu_cores_min": float(np.min(cores)),
        "idle_cpu_cores_max": float(np.max(cores)),
        "idle_joint_vectors_per_s": float(np.median(rates)),
        "rss_idle_mb": rss_mb(pid),
        "rss_anon_idle_mb": rss_mb(pid, "RssAnon"),
    }


def parse_utc(text: str) -> float:
    """Seconds since the epoch of a station timestamp (UTC, ms)."""
    return datetime.strptime(text, "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=UTC).timestamp()


def busy_figures(stack: Stack, bodies: int, figures: dict[str, float]) -> None:
    """Round trips against the bare-Zenoh baseline, then `bodies` measurement cycles."""
    baseline = subprocess.Popen(
        [sys.executable, "-c", BASELINE, stack.endpoint],
        env=stack.env,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert baseline.stdout.readline().strip() == "ready"
    time.sleep(0.5)
    roundtrips_ms(stack.session, stack.keys.command("status"), 20)  # warm-up
    figures["cmd_roundtrip_median_ms"] = float(
        np.median(roundtrips_ms(stack.session, stack.keys.command("status"), 300))
    )
    roundtrips_ms(stack.session, "bench/baseline", 20)
    figures["bare_zenoh_roundtrip_median_ms"] = float(
        np.median(roundtrips_ms(stack.session, "bench/baseline", 300))
    )
    try:
        cycles(stack, bodies, figures)
    finally:
        baseline.stdin.close()
        try:
            baseline.wait(10)
        except subprocess.TimeoutExpired:
            baseline.kill()


def cycles(stack: Stack, bodies: int, figures: dict[str, float]) -> None:
    """Calibration, then `bodies` measurement cycles (the bare baseline still serving)."""
    assert stack.query("calibrate", {"method": "posture", "robots": ["r1", "r2", "r3", "r4"]})["ok"]
    stack.wait_state("idle", 600)
    received: list[tuple[float, dict]] = []
    lock = threading.Lock()

    def on_result(sample) -> None:
        with lock:
            received.append((time.time(), json.loads(sample.payload.to_string())))

    sub = stack.session.declare_subscriber(stack.keys.results("**"), on_result)
    per_posture, cycle_share, cpu_share, rss_after = [], [], [], []
    pid = stack.procs["stationd"].pid
    idle_fraction = figures["idle_cpu_cores"]  # CAN streams, heartbeats, polling
    roundtrips_ms(stack.session, stack.keys.command("ack"), 10)  # warm-up
    t_idle = time.time()
    figures["loop_cmd_roundtrip_idle_median_ms"] = float(
        np.median(roundtrips_ms(stack.session, stack.keys.command("ack"), 100))
    )
    idle_waits = loop_latencies_ms(stack, t_idle, time.time())
    figures["loop_latency_idle_median_ms"] = float(np.median(idle_waits))
    for body in range(bodies):
        cpu0 = tree_cpu_s(pid)
        t0 = time.perf_counter()
        assert stack.query("measure")["ok"]
        stack.wait_state("measuring", 60)
        if body == 0:
            t_cycle = time.time()
            stop, pings = threading.Event(), {"ack": [], "status": [], "bare": []}
            pinger = threading.Thread(
                target=ping_during, args=(stack.session, stack.keys, stop, pings)
            )
            pinger.start()
        stack.wait_state("idle", 600)
        wall = time.perf_counter() - t0
        if body == 0:
            stop.set()
            pinger.join()
            figures["loop_cmd_roundtrip_cycle_median_ms"] = float(np.median(pings["ack"]))
            figures["loop_cmd_roundtrip_cycle_p95_ms"] = float(np.percentile(pings["ack"], 95))
            figures["cmd_roundtrip_cycle_median_ms"] = float(np.median(pings["status"]))
            figures["bare_zenoh_roundtrip_cycle_median_ms"] = float(np.median(pings["bare"]))
            waits = loop_latencies_ms(stack, t_cycle, time.time())
            figures["loop_latency_cycle_median_ms"] = float(np.median(waits))
            figures["loop_latency_cycle_p95_ms"] = float(np.percentile(waits, 95))
        time.sleep(0.2)
        _, result = received[-1]
        timed = [f for f in result["features"] if "timing_ms" in f]
        per_posture += [f["timing_ms"]["joints"] + f["timing_ms"]["vision"] for f in timed]
        by_robot: dict[str, list[dict]] = {}
        for f in timed:
            by_robot.setdefault(f["robot"], []).append(f["timing_ms"])
        slowest = max(by_robot.values(), key=lambda ts: sum(t["move"] + t["capture"] for t in ts))
        busy_s = sum(t["move"] + t["capture"] for t in slowest) / 1e3
        cycle_s = parse_utc(result["finished"]) - parse_utc(result["started"])
        cycle_share.append(1e3 * (cycle_s - busy_s) / len(slowest))
        cpu_share.append(1e3 * (tree_cpu_s(pid) - cpu0 - idle_fraction * wall) / len(timed))
        figures.setdefault("cycle_wall_s_first_body", wall)
        rss_after.append(rss_mb(pid))
        print(f"body {body + 1}: rss {rss_after[-1]:.1f} MB", file=sys.stderr, flush=True)
    sub.undeclare()
    figures["overhead_per_posture_median_ms"] = float(np.median(per_posture))
    figures["overhead_cycle_per_posture_ms"] = float(np.median(cycle_share))
    # the first body carries the pings (some 600 queries) and the first cycle's setup
    figures["daemon_cpu_per_posture_first_body_ms"] = cpu_share[0]
    figures["daemon_cpu_per_posture_ms"] = float(np.median(cpu_share[1:] or cpu_share))
    figures["cmd_to_bare_zenoh_ratio"] = (
        figures["cmd_roundtrip_median_ms"] / figures["bare_zenoh_roundtrip_median_ms"]
    )
    figures["cmd_to_bare_zenoh_cycle_ratio"] = (
        figures["cmd_roundtrip_cycle_median_ms"] / figures["bare_zenoh_roundtrip_cycle_median_ms"]
    )
    figures["result_publish_latency_ms"] = float(
        np.median([1e3 * (t - parse_utc(r["finished"])) for t, r in received])
    )
    if len(rss_after) >= 3:
        later = rss_after[1:]
        figures["rss_growth_mb_per_body"] = float(np.polyfit(np.arange(len(later)), later, 1)[0])
    figures["rss_first_body_mb"] = rss_after[0]
    figures |= sim_zones(stack)
    figures["rss_mb"] = rss_mb(stack.procs["stationd"].pid)
    figures["rss_anon_mb"] = rss_mb(stack.procs["stationd"].pid, "RssAnon")
    figures["rss_vision_workers_mb"] = sum(rss_mb(c) for c in children(pid))


def sim_zones(stack: Stack) -> dict[str, float]:
    """The simulator's own count of two robots in one zone at once (see the docstring)."""
    key = f"sim/{stack.keys.station_id}/zones"
    (reply,) = stack.session.get(key, timeout=15.0)
    zones = json.loads(reply.ok.payload.to_string())
    return {"sim_zone_violations": zones["violations"], "sim_zone_stays": zones["stays"]}


CAMERA_SERVER = """
import asyncio, numpy as np
from sim_devices.sim_camera import SimCamera, SimCameraConfig
image = (np.arange(1280 * 1024) % 251).astype(np.uint8).reshape(1024, 1280)
async def main():
    cam = SimCamera(lambda exposure_us: image, SimCameraConfig(render_in_thread=False))
    await cam.start()
    print(cam.port, flush=True)
    await asyncio.Event().wait()
asyncio.run(main())
"""
ROBOT_SERVER = """
import asyncio, sys
from sim_devices.sim_robot import SimRobotConfig, SimRobotController
postures = {1: [0.0] * 6, 2: [90.0, 0.0, 0.0, 0.0, 0.0, 0.0]}
async def main():
    robot = SimRobotController(SimRobotConfig(postures, time_scale=float(sys.argv[1])))
    await robot.start()
    print(robot.modbus_port, flush=True)
    await asyncio.Event().wait()
asyncio.run(main())
"""


@contextlib.contextmanager
def served(code: str, *args: str):
    """A sim device in a process of its own; yields the TCP port it prints."""
    proc = subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE, text=True)
    try:
        yield int(proc.stdout.readline())
    finally:
        proc.kill()
        proc.wait(10)


async def camera_cpu_ms(captures: int) -> float:
    """This process's CPU per capture of a 1280x1024 frame (ms)."""
    from drivers.camera.network_camera import NetworkCamera, NetworkCameraConfig

    with served(CAMERA_SERVER) as port:
        camera = NetworkCamera(NetworkCameraConfig("127.0.0.1", port))
        await camera.connect()
        for _ in range(5):
            await camera.capture(10.0)
        c0 = time.process_time()
        for _ in range(captures):
            frame = await camera.capture(10.0)
        cpu = time.process_time() - c0
        assert frame.image.shape == (1024, 1280)
        await camera.close()
    return 1e3 * cpu / captures


async def motion_cpu(moves: int, time_scale: float) -> tuple[float, float]:
    """(this process's CPU per move_to in ms, Modbus requests per move) between two postures
    90 deg apart, the sim robot at `time_scale`."""
    from drivers.modbus_tcp import ModbusTcpConfig
    from drivers.robot_motion.client import ModbusRobotMotion, RobotMotionConfig

    with served(ROBOT_SERVER, str(time_scale)) as port:
        motion = ModbusRobotMotion(RobotMotionConfig(ModbusTcpConfig(port=port)))
        requests = [0]
        request = motion._request

        async def counted(what, op):
            requests[0] += 1
            return await request(what, op)

        motion._request = counted  # every request the driver makes, the heartbeat's included
        await motion.connect()
        for k in range(4):  # both moves made once: their durations known
            await motion.move_to(1 + k % 2, 60.0)
        requests[0], c0 = 0, time.process_time()
        for k in range(moves):
            await motion.move_to(1 + k % 2, 60.0)
        cpu = time.process_time() - c0
        await motion.close()
    return 1e3 * cpu / moves, requests[0] / moves


def driver_figures(captures: int, moves: int, real_moves: int) -> dict[str, float]:
    """See `--drivers` in the module docstring."""
    import asyncio

    out = {"camera_capture_cpu_ms": asyncio.run(camera_cpu_ms(captures))}
    out["motion_move_cpu_ms"], out["motion_requests_per_move"] = asyncio.run(
        motion_cpu(moves, 0.01)
    )
    out["motion_move_cpu_real_ms"], out["motion_requests_per_move_real"] = asyncio.run(
        motion_cpu(real_moves, 1.0)
    )
    out["load_average_1min"] = os.getloadavg()[0]
    return out


def gil_figures(threads: int, images: int, repeats: int = 3) -> dict[str, float]:
    """One thread vs `threads` threads on the same vision work (see the module docstring)."""
    import cv2
    from bench_vision import random_sheet

    from sim_devices.camera_render import render_hole, render_surface
    from station.vision import load_sensor_model, measure_hole, measure_surface_point

    cv2.setNumThreads(1)
    sensor = load_sensor_model(
        Path(__file__).resolve().parents[1] / "config/sensors/line_cross_v1.toml"
    )
    rng = np.random.default_rng(7)
    work = []
    for i in range(images):
        if i % 2:
            work.append(
                (measure_surface_point, (render_surface(sensor, random_sheet(rng), rng), sensor))
            )
        else:
            image = render_hole(sensor, random_sheet(rng), 12.0, rng)
            work.append((measure_hole, (image, sensor, 12.0)))

    def run(items: list) -> None:
        for fn, args in items:
            fn(*args)

    run(work[:2])  # warm-up
    ones, manys = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run(work)
        ones.append(time.perf_counter() - t0)
        pool = [threading.Thread(target=run, args=(work[k::threads],)) for k in range(threads)]
        t0 = time.perf_counter()
        for t in pool:
            t.start()
        for t in pool:
            t.join()
        manys.append(time.perf_counter() - t0)
    t1, tn = float(np.median(ones)), float(np.median(manys))
    held = (tn / t1 - 1.0 / threads) / (1.0 - 1.0 / threads)
    return {
        "vision_1_thread_s": t1,
        f"vision_{threads}_threads_s": tn,
        "vision_thread_speedup": t1 / tn,
        "vision_gil_held_fraction": min(1.0, max(0.0, held)),
        "load_average_1min": os.getloadavg()[0],
    }


def children(pid: int) -> list[int]:
    """The live child processes of a process (stationd's vision workers)."""
    tasks = Path(f"/proc/{pid}/task").iterdir()
    return [int(c) for t in tasks for c in (t / "children").read_text().split()]


def workers_loaded(pid: int, timeout_s: float = 60.0) -> None:
    """Wait until stationd's vision workers (loading after READY) use no CPU for 0.5 s."""
    deadline = time.monotonic() + timeout_s
    before = tree_cpu_s(pid) - cpu_s(pid)
    while time.monotonic() < deadline:
        time.sleep(0.5)
        now = tree_cpu_s(pid) - cpu_s(pid)
        if now == before:
            return
        before = now
    raise RuntimeError("stationd's vision workers still busy after start")


def tree_cpu_s(pid: int) -> float:
    """CPU seconds of a process and of its live children."""
    total = cpu_s(pid)
    for child in children(pid):
        with contextlib.suppress(FileNotFoundError):  # ended meanwhile
            total += cpu_s(child)
    return total


def pool_figures(images: int, robots: int = 4, repeats: int = 3) -> dict[str, float]:
    """`VisionPool` of processes against one of threads (both sized to the cores): `robots`
    robots each measure `images` images one after the other, the robots concurrently, as the
    cycle does; wall time per image and CPU per image (this process and its workers)."""
    import asyncio

    from bench.bench_vision import random_sheet
    from sim_devices.camera_render import render_hole, render_surface
    from station.daemon.vision import VisionPool
    from station.features import load_features
    from station.vision import load_sensor_model

    root = Path(__file__).resolve().parents[1]
    sensor = load_sensor_model(root / "config/sensors/line_cross_v1.toml")
    features = load_features(root / "config/features.toml").features
    rng = np.random.default_rng(7)
    work = []
    for i in range(images):
        f = features[i % len(features)]
        if f.kind == "hole":
            image = render_hole(sensor, random_sheet(rng), f.diameter_mm, rng)
        else:
            image = render_surface(sensor, random_sheet(rng), rng)
        work.append((image, f))
    names = [f"r{k + 1}" for k in range(robots)]
    out: dict[str, float] = {"load_average_1min": os.getloadavg()[0]}
    for kind in ("process", "thread"):
        pool = VisionPool(dict.fromkeys(names, sensor), kind)

        async def robot(pool: VisionPool, name: str) -> None:
            for image, f in work:
                await pool.measure(name, image, f, np.eye(4), {})

        async def body(pool: VisionPool) -> None:
            await asyncio.gather(*(robot(pool, n) for n in names))

        asyncio.run(body(pool))  # warm-up: workers started, first images
        walls, cpus = [], []
        for _ in range(repeats):
            c0, t0 = tree_cpu_s(os.getpid()), time.perf_counter()
            asyncio.run(body(pool))
            walls.append(time.perf_counter() - t0)
            cpus.append(tree_cpu_s(os.getpid()) - c0)
        pool.close()
        n = robots * images
        out[f"vision_{kind}_pool_wall_per_image_ms"] = 1e3 * float(np.median(walls)) / n
        out[f"vision_{kind}_pool_cpu_per_image_ms"] = 1e3 * float(np.median(cpus)) / n
    out["vision_pool_workers"] = float(pool.workers)
    return out


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--bodies", type=int, default=2)
    p.add_argument("--idle-only", action="store_true", help="start-up and idle figures only")
    p.add_argument("--idle-windows", type=int, default=5, help="idle CPU windows (median)")
    p.add_argument("--idle-window-s", type=float, default=2.0)
    p.add_argument("--gil", type=int, metavar="N", help="only the vision threads test, N threads")
    p.add_argument("--gil-images", type=int, default=16)
    p.add_argument("--pool", action="store_true", help="only the vision pool test")
    p.add_argument("--drivers", action="store_true", help="only the camera and motion drivers")
    p.add_argument("--drivers-captures", type=int, default=100)
    p.add_argument("--drivers-moves", type=int, default=60)
    p.add_argument("--drivers-real-moves", type=int, default=6)
    p.add_argument("--pool-images", type=int, default=8, help="images per robot")
    args = p.parse_args()
    if args.pool:
        report("vision pool: processes vs threads", pool_figures(args.pool_images), args.json)
        return
    if args.drivers:
        figures = driver_figures(args.drivers_captures, args.drivers_moves, args.drivers_real_moves)
        report("drivers: CPU per operation against sim devices", figures, args.json)
        return
    if args.gil:
        report("vision: one thread vs N", gil_figures(args.gil, args.gil_images), args.json)
        return
    work = Path(tempfile.mkdtemp(prefix="bench-daemon-"))
    os.environ[LATENCY_LOG_ENV] = str(work / LATENCY_LOG)  # stationd inherits it
    # the daemon's plumbing, not accuracy: the per-unit sensor term off (every sensor its
    # nominal file), so that method 1 needs no sensor calibration first
    stack = Stack(work, time_scale=0.01, bodies=args.bodies, sensor_units=False)
    figures: dict[str, float] = {}
    try:
        stack.start()
        starts = []
        for _ in range(3):
            # SIGTERM at once after READY can hang stationd's stop: the PLC driver's heartbeat
            # task may swallow its cancellation (Python 3.11 asyncio.wait_for race), and close()
            # awaits it; let the first exchanges end first
            time.sleep(1.0)
            stack.procs["stationd"].terminate()
            stack.procs["stationd"].wait(15)
            t0 = time.perf_counter()
            stack.start_daemon()
            starts.append(time.perf_counter() - t0)
        figures["start_to_ready_s"] = float(np.median(starts))
        time.sleep(1.0)  # readers connected, first status refreshes done
        workers_loaded(stack.procs["stationd"].pid)
        figures |= idle_load(stack, args.idle_windows, args.idle_window_s)
        if not args.idle_only:
            busy_figures(stack, args.bodies, figures)
    finally:
        stack.stop()
    report("bench_daemon (router, station-sim, stationd as processes)", figures, args.json)
    if figures.get("sim_zone_violations"):
        raise SystemExit(f"the sim saw {figures['sim_zone_violations']} zone violations")


if __name__ == "__main__":
    main()
