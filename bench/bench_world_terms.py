"""Size of each robot truth term of a world at the flange, over every measuring posture.

Run: .venv/bin/python -m bench.bench_world_terms [--world config/sim/world.toml] [--hours 3]
     [--json PATH]

Pure truth, no station: for every robot and programmed measuring posture, the true flange
position (`TruthRobot.H_w_f`, all joints approached from +) with every term on, against the
same with one term switched off (its world-file section `enabled = false`), the world clock at
`--hours` into the shift. Keys `<term>_flange_rms_mm` / `<term>_flange_max_mm` over all robots;
`backlash` compares the two approach directions (all joints from + against all from −), i.e.
twice the half-width.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from bench.common import parser, report
from bench.harness import ROOT
from sim_devices.world import World
from sim_devices.world_config import load_world_config

TERMS = ("transmission_error", "link_bending", "thermal")


def flange_positions(world: World, approach: float) -> np.ndarray:
    """True flange positions (W, mm) of every robot at every measuring posture."""
    programs = tomllib.loads((ROOT / "config/sim/programs.toml").read_text())["postures"]
    dT = world.arm_temperature_c() - world.config.thermal.reference_c
    out = []
    for p in programs:
        r = world.robot(p["robot"])
        q = r.truth.joints_from_controller(np.radians(p["joints_deg"]))
        out.append(r.truth.H_w_f(q, np.full(6, approach), dT)[:3, 3])
    return np.array(out)


def run(world_file: Path, hours: float) -> dict[str, float]:
    cfg = load_world_config(world_file)

    def world(config) -> World:
        w = World(config, world_file.parent)
        w.clock_s = 3600.0 * hours
        return w

    full = world(cfg)
    ref = flange_positions(full, 1.0)
    out: dict[str, float] = {}
    for term in TERMS:
        section = getattr(cfg, term)
        off = cfg.model_copy(update={term: section.model_copy(update={"enabled": False})})
        d = np.linalg.norm(flange_positions(world(off), 1.0) - ref, axis=1)
        out[f"{term}_flange_rms_mm"] = float(np.sqrt(np.mean(d**2)))
        out[f"{term}_flange_max_mm"] = float(d.max())
    d = np.linalg.norm(flange_positions(full, -1.0) - ref, axis=1)
    out["backlash_flange_rms_mm"] = float(np.sqrt(np.mean(d**2)))
    out["backlash_flange_max_mm"] = float(d.max())
    out["arm_temperature_c"] = full.arm_temperature_c()
    out["postures"] = float(len(ref))
    return out


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--world", type=Path, default=ROOT / "config/sim/world.toml")
    p.add_argument("--hours", type=float, default=3.0, help="world clock (h into the shift)")
    args = p.parse_args()
    report(f"bench_world_terms ({args.world.name})", run(args.world, args.hours), args.json)


if __name__ == "__main__":
    main()
