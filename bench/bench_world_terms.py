"""Size of each robot truth term of a world at the flange, over every measuring posture.

Run: .venv/bin/python -m bench.bench_world_terms [--world config/sim/world.toml] [--hours 3]
     [--json PATH]

Pure truth, no station: for every robot and programmed measuring posture, the true flange
position (`TruthRobot.H_w_f`, all joints approached from +) with every term on, against the
same with one term switched off (its world-file section `enabled = false`), the world clock at
`--hours` into the shift. Keys `<term>_flange_rms_mm` / `<term>_flange_max_mm` over all robots;
`backlash` compares the two approach directions (all joints from + against all from −), i.e.
twice the half-width.

Method 2's budget (keys `method2_<term>_...`): the uncompensated method 2 puts the nominal
(rigid, catalogue DH) model between a measured base frame and a measured hand-eye. For each
robot term *alone* (every other robot term off, the same posture set), the feature point
(`P_S` on the optical axis, through the true hand-eye) by the nominal model against the truth:
`_true_frames_` with the true base and hand-eye (no calibration error), `_best_fit_` with the
base frame and the feature point on the flange fitted by least squares to those very postures
(a floor no calibration reaches). Max and median over all robots' measuring postures, mm.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from bench.common import parser, report
from bench.harness import ROOT
from sim_devices.world import World
from sim_devices.world_config import WorldConfig, load_world_config
from station.geometry import compose, from_axis_angle, transform_points
from station.kinematics import fk_batch
from station.kinematics.robot_model import load_robot_model

TERMS = ("transmission_error", "link_bending", "thermal")
P_S = np.array([0.0, 0.0, 200.0])  # the feature point in S: on the optical axis, mm
# Method 2's robot terms, each alone: the world-file switch that keeps it.
METHOD2_TERMS = (
    "link_errors",
    "zero_offsets",
    "joint_compliance",
    "link_bending",
    "transmission_error",
    "thermal",
    "backlash",
)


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


def only(cfg: WorldConfig, term: str) -> WorldConfig:
    """The world with every robot truth term off but `term` (install errors kept)."""
    off = {"enabled": False}
    keep = {t: getattr(cfg, t) for t in ("transmission_error", "link_bending", "thermal")}
    update: dict = {t: (v if t == term else v.model_copy(update=off)) for t, v in keep.items()}
    update["backlash"] = cfg.backlash if term == "backlash" else cfg.backlash.model_copy(update=off)
    update["robot_terms"] = cfg.robot_terms.model_copy(
        update={
            "geometric_link_errors": term == "link_errors",
            "gravity_joint_compliance": term == "joint_compliance",
        }
    )
    if term != "zero_offsets":
        zero = (0.0,) * 6
        update["robots"] = [
            r.model_copy(update={"joint_zero_offsets_deg": zero}) for r in cfg.robots
        ]
    return cfg.model_copy(update=update)


def method2_errors(world: World, world_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """Feature-point errors (mm) of the nominal model at every measuring posture: with the true
    base and hand-eye, and with both fitted to the postures (see the module docstring)."""
    programs = tomllib.loads((ROOT / "config/sim/programs.toml").read_text())["postures"]
    dT = world.arm_temperature_c() - world.config.thermal.reference_c
    true_frames, best_fit = [], []
    for name, r in world.robots.items():
        nominal = load_robot_model(world_dir / r.config.model_file)
        q_ctrl = np.radians([p["joints_deg"] for p in programs if p["robot"] == name])
        q = r.truth.joints_from_controller(q_ctrl)
        H_f_s = compose(r.H_f_k, r.H_k_s)
        p_f = transform_points(H_f_s, P_S)
        truth = np.array([transform_points(r.truth.H_w_f(qi, np.ones(6), dT), p_f) for qi in q])
        F = fk_batch(nominal, nominal.joints_from_controller(q_ctrl))
        nom = np.array([transform_points(r.truth.H_w_b @ Fi, p_f) for Fi in F])
        true_frames.append(np.linalg.norm(nom - truth, axis=1))

        def residual(x: np.ndarray, F=F, truth=truth, p_f=p_f, H=r.truth.H_w_b) -> np.ndarray:
            D = from_axis_angle(x[:3])
            D[:3, 3] = x[3:6]
            H_b = compose(H, D)
            return np.concatenate(
                [
                    transform_points(H_b @ Fi, p_f + x[6:]) - t
                    for Fi, t in zip(F, truth, strict=True)
                ]
            )

        fit = least_squares(residual, np.zeros(9))
        best_fit.append(np.linalg.norm(fit.fun.reshape(-1, 3), axis=1))
    return np.concatenate(true_frames), np.concatenate(best_fit)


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
    for term in (*METHOD2_TERMS, "all"):
        w = full if term == "all" else world(only(cfg, term))
        for kind, d in zip(
            ("true_frames", "best_fit"), method2_errors(w, world_file.parent), strict=True
        ):
            out[f"method2_{term}_{kind}_max_mm"] = float(d.max())
            out[f"method2_{term}_{kind}_median_mm"] = float(np.median(d))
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
