"""Method 1's posture error split along its chain, per robot, against the world's truth.

Run: .venv/bin/python -m bench.bench_method1_chain [--world PATH] [--json PATH]

One method-1 calibration of every robot (bench/harness.py, real drivers), then, per robot, at
its measuring postures (the robot moved there again) and the feature point of each (in S):
`<robot>_total_*` the calibrated H_w_s(j) against the truth (as bench_method1's posture
error); `<robot>_bench_chain_*` only H_g_s calibrated (the true target pose at the posture
times the calibrated H_g_s); `<robot>_tracker_*` only the tracker's part calibrated (H_w_t ·
H_t_g(j) times the true H_g_s); `<robot>_body_frame_*` the H_w_t error alone at the features.
Then each of H_g_s's four bench measurements alone (the other three true), the error of H_g_s
over a ±30 mm cube around (0, 0, 200) mm in S: `<robot>_alone_{H_a_s,H_a_k_sensor,H_a_g,
H_a_k_target}_max_mm` (the sensor's plate spheres with the arm's, the sensor key, the target's
nests by the arm, the target key). Max / median in mm.
"""

from __future__ import annotations

import asyncio
import logging
from pathlib import Path
from typing import Any

import numpy as np

from bench.common import parser, report
from bench.harness import ROOT, BenchStation
from station.calibration.method1 import sensor_on_target
from station.geometry import invert, transform_points

BENCH_PIECES = ("H_a_s", "H_a_k_sensor", "H_a_g", "H_a_k_target")
_G = np.array([-30.0, 0.0, 30.0])
CUBE_S_MM = np.array([[x, y, 200.0 + z] for x in _G for y in _G for z in _G])


def true_bench_pieces(world: Any, H_k_s: np.ndarray) -> dict[str, np.ndarray]:
    """The world's true bench-chain pieces (`BENCH_PIECES`) of a robot whose sensor sits at
    `H_k_s` in its key frame (the truth, for scoring only)."""
    bench = world.config.bench
    return {
        "H_a_s": bench.H_a_s.H,
        "H_a_k_sensor": bench.H_a_s.H @ invert(H_k_s),
        "H_a_g": bench.H_a_g.H,
        "H_a_k_target": bench.H_a_g.H @ invert(world.H_k_g),
    }


async def run(world: Path) -> dict[str, float]:
    async with BenchStation(time_scale=0.001, bodies=1, world=world) as st:
        robots = [r.name for r in st.config.robots]
        record, _ = await st.calibrate("posture", robots)
        w = st.cell.world
        H_w_t = np.array(record["H_w_t"])
        body = H_w_t @ invert(w.H_w_t)
        out: dict[str, float] = {}
        for robot in robots:
            rec, r = record["robots"][robot], w.robot(robot)
            H_g_s_true = invert(w.H_k_g) @ r.H_k_s
            H_g_s = np.array(rec["H_g_s"])
            parts: dict[str, list[float]] = {k: [] for k in ("total", "bench_chain", "tracker")}
            parts["body_frame"] = []
            for f in st.features.for_robot(robot):
                await st.drivers.robots[robot].motion.move_to(f.posture, 60.0)
                H_true = w.H_w_s(robot)
                H_w_g_true = H_true @ invert(r.H_k_s) @ w.H_k_g
                p = transform_points(invert(H_true), f.nominal)
                posture = rec["postures"][str(f.posture)]
                H_w_g = H_w_t @ np.array(posture["H_t_g"])
                for key, H in (
                    ("total", np.array(posture["H_w_s"])),
                    ("bench_chain", H_w_g_true @ H_g_s),
                    ("tracker", H_w_g @ H_g_s_true),
                ):
                    parts[key].append(float(np.linalg.norm(transform_points(H, p) - f.nominal)))
                parts["body_frame"].append(
                    float(np.linalg.norm(transform_points(body, f.nominal) - f.nominal))
                )
            for key, errs in parts.items():
                out[f"{robot}_{key}_max_mm"] = max(errs)
                out[f"{robot}_{key}_median_mm"] = float(np.median(errs))
            true = true_bench_pieces(w, r.H_k_s)
            ref = transform_points(H_g_s_true, CUBE_S_MM)
            for piece in BENCH_PIECES:
                H = sensor_on_target(**dict(true, **{piece: np.array(rec[piece])})).H_g_s
                d = np.linalg.norm(transform_points(H, CUBE_S_MM) - ref, axis=1)
                out[f"{robot}_alone_{piece}_max_mm"] = float(d.max())
        return out


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--world", type=Path, default=ROOT / "config/sim/world.toml")
    args = p.parse_args()
    logging.basicConfig(level=logging.WARNING)
    logging.getLogger("can.interfaces.socketcand").setLevel(logging.ERROR)
    figures = asyncio.run(run(args.world))
    report(f"bench_method1_chain ({args.world.name})", figures, args.json)


if __name__ == "__main__":
    main()
