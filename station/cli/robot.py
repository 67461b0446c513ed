"""`stationctl robot fk|ik|identify`: kinematics for commissioning engineers.

Joint angles on this command line are the controller's (deg); the robot file's controller
convention converts them to model angles. Output is JSON on stdout; exit 1 on any failure.

- `fk --robot FILE --joints-deg J1,...,J6` → `{"H_b_f": [[4×4]], "units": "mm"}` (plus `H_b_tool`
  when the model has a tool).
- `ik --robot FILE --pose-json POSE`: POSE is JSON text, or `@PATH` of a JSON file, holding
  `{"H_b_f": [[4×4]]}` (flange target) or `{"H_b_tool": [[4×4]]}` (tool target, the model's tool),
  optionally `"seed_deg": [J1, ..., J6]` (controller angles; default: zeros clamped into the
  limits). Prints `{"joints_deg": [...], "frame": ..., "iterations": ..., "position_error_mm": ...,
  "rotation_error_deg": ...}`, or `{"error": "unreachable" | "joint_limit" | "no_convergence",
  "message": ...}` with exit 1.
- `identify --robot FILE --csv MEASUREMENTS [--out FILE] [--holdout-every K]
  [--smr-guess-mm X,Y,Z]`: rows `j1_deg,...,j6_deg,x_mm,y_mm,z_mm`; every K-th row (default 5,
  0 = none) is held out of the fit and only evaluated. Writes the identified model (TOML, or JSON
  for a `.json` name; default `<robot stem>_identified.toml` next to the CSV) and prints the
  identification report.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import numpy as np

from station.config import ConfigError
from station.kinematics import (
    IKError,
    JointLimitError,
    KinematicsError,
    NoConvergenceError,
    RobotKinematics,
    RobotModel,
    UnreachableError,
    identify,
    ik,
    load_robot_model,
    read_measurements,
    save_robot_model,
)

_IK_ERROR_KINDS = {
    UnreachableError: "unreachable",
    JointLimitError: "joint_limit",
    NoConvergenceError: "no_convergence",
}


class UsageError(ValueError):
    """A bad command-line value (names the option)."""


def _numbers(text: str, option: str, count: int) -> np.ndarray:
    try:
        values = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise UsageError(
            f"{option}: expected {count} comma-separated numbers, got {text!r}"
        ) from None
    if values.shape != (count,) or not np.all(np.isfinite(values)):
        raise UsageError(f"{option}: expected {count} comma-separated numbers, got {text!r}")
    return values


def _matrix(value: Any, key: str) -> np.ndarray:
    H = np.asarray(value, dtype=float) if isinstance(value, list) else None
    if H is None or H.shape != (4, 4):
        raise UsageError(f"--pose-json: {key}: expected a 4×4 array of numbers")
    return H


def _print(payload: dict[str, Any]) -> None:
    print(json.dumps(payload, indent=2))


def _controller_seed(model: RobotModel, seed_deg: Any) -> np.ndarray:
    """Seed in model angles (rad) from controller degrees (None: zeros clamped to the limits)."""
    if seed_deg is None:
        q = model.joints_from_controller(np.zeros(model.n_joints))
        return cast(np.ndarray, np.clip(q, model.q_min_rad, model.q_max_rad))
    seed = np.asarray(seed_deg, dtype=float) if isinstance(seed_deg, list) else None
    if seed is None or seed.shape != (model.n_joints,):
        raise UsageError(f"--pose-json: seed_deg: expected {model.n_joints} numbers")
    return model.joints_from_controller(np.radians(seed))


def _load_pose(text: str) -> dict[str, Any]:
    if text.startswith("@"):
        try:
            text = Path(text[1:]).read_text()
        except OSError as exc:
            raise UsageError(f"--pose-json: cannot read {text[1:]}: {exc.strerror}") from None
    try:
        pose = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UsageError(f"--pose-json: not valid JSON: {exc}") from None
    if not isinstance(pose, dict):
        raise UsageError("--pose-json: expected a JSON object")
    unknown = set(pose) - {"H_b_f", "H_b_tool", "seed_deg"}
    if unknown:
        raise UsageError(f"--pose-json: unknown key(s) {sorted(unknown)}")
    if ("H_b_f" in pose) == ("H_b_tool" in pose):
        raise UsageError("--pose-json: give exactly one of H_b_f and H_b_tool")
    return pose


def run_fk(args: argparse.Namespace) -> int:
    model = load_robot_model(args.robot)
    q_ctrl = np.radians(_numbers(args.joints_deg, "--joints-deg", model.n_joints))
    kin = RobotKinematics(model)
    q = model.joints_from_controller(q_ctrl)
    outside = [
        f"J{i + 1} {np.degrees(q[i]):.3f}° (limits {np.degrees(lo):.1f}..{np.degrees(hi):.1f}°)"
        for i, (lo, hi) in enumerate(zip(model.q_min_rad, model.q_max_rad, strict=True))
        if not lo <= q[i] <= hi
    ]
    if outside:  # the pose is still computed: FK is defined everywhere, the robot is not
        print(f"warning: outside the joint limits: {', '.join(outside)}", file=sys.stderr)
    H_b_f = kin.fk(q)
    out: dict[str, Any] = {"H_b_f": H_b_f.tolist(), "units": "mm"}
    if model.H_f_tool is not None:
        out["H_b_tool"] = (H_b_f @ model.H_f_tool).tolist()
    _print(out)
    return 0


def run_ik(args: argparse.Namespace) -> int:
    model = load_robot_model(args.robot)
    pose = _load_pose(args.pose_json)
    key, frame = ("H_b_f", "flange") if "H_b_f" in pose else ("H_b_tool", "tool")
    target = _matrix(pose[key], key)
    seed = _controller_seed(model, pose.get("seed_deg"))
    tool = np.eye(4) if frame == "flange" else None
    try:
        sol = ik(RobotKinematics(model), target, seed, tool=tool)
    except IKError as exc:
        kind = next(v for k, v in _IK_ERROR_KINDS.items() if isinstance(exc, k))
        _print({"error": kind, "message": str(exc)})
        return 1
    _print(
        {
            "joints_deg": np.degrees(model.joints_to_controller(sol.q_rad)).tolist(),
            "frame": frame,
            "iterations": sol.iterations,
            "position_error_mm": sol.position_error_mm,
            "rotation_error_deg": float(np.degrees(sol.rotation_error_rad)),
        }
    )
    return 0


def run_identify(args: argparse.Namespace) -> int:
    robot_path = Path(args.robot)
    model = load_robot_model(robot_path)
    Q_ctrl_deg, P_t = read_measurements(args.csv, model.n_joints)
    Q = model.joints_from_controller(np.radians(Q_ctrl_deg))
    holdout = np.zeros(len(Q), dtype=bool)
    if args.holdout_every < 0:
        raise UsageError(f"--holdout-every: expected 0 or more, got {args.holdout_every}")
    if args.holdout_every:
        holdout[args.holdout_every - 1 :: args.holdout_every] = True
    smr = _numbers(args.smr_guess_mm, "--smr-guess-mm", 3)
    result = identify(
        model,
        Q[~holdout],
        P_t[~holdout],
        smr_guess_mm=smr,
        holdout_Q_rad=Q[holdout] if holdout.any() else None,
        holdout_P_t_mm=P_t[holdout] if holdout.any() else None,
    )
    out = (
        Path(args.out) if args.out else Path(args.csv).parent / f"{robot_path.stem}_identified.toml"
    )
    header = (
        f"Identified from {args.csv} ({result.report.n_poses} poses, "
        f"{result.report.n_holdout} held out) by `stationctl robot identify`.\n"
        f"Residual RMS {result.report.residual_rms_mm:.4f} mm; the tracker←base transform and "
        "the SMR offset are in the identification report."
    )
    save_robot_model(result.model, out, header)
    report = result.report.to_dict()
    report["model_file"] = str(out)
    report["csv"] = str(args.csv)
    _print(report)
    return 0


def _guarded(func: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """`func` with config, usage and kinematics errors printed to stderr and exit code 1."""

    def run(args: argparse.Namespace) -> int:
        try:
            return func(args)
        except ConfigError as exc:
            for line in exc.errors:
                print(line, file=sys.stderr)
        except (UsageError, KinematicsError) as exc:
            print(f"stationctl robot {args.robot_command}: {exc}", file=sys.stderr)
        return 1

    return run


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("robot", help="robot kinematics: fk, ik, identify")
    sub = p.add_subparsers(dest="robot_command", required=True, metavar="ACTION")

    fk = sub.add_parser("fk", help="flange pose for controller joint angles")
    fk.add_argument("--robot", required=True, help="robot model file (.toml or .json)")
    fk.add_argument("--joints-deg", required=True, help="J1,...,Jn controller angles in deg")
    fk.set_defaults(func=_guarded(run_fk))

    ikp = sub.add_parser("ik", help="controller joint angles for a flange or tool pose")
    ikp.add_argument("--robot", required=True, help="robot model file (.toml or .json)")
    ikp.add_argument("--pose-json", required=True, help="target as JSON text or @FILE")
    ikp.set_defaults(func=_guarded(run_ik))

    idp = sub.add_parser("identify", help="identify the kinematic model from tracker data")
    idp.add_argument("--robot", required=True, help="nominal robot model file")
    idp.add_argument("--csv", required=True, help="rows j1_deg,...,jn_deg,x_mm,y_mm,z_mm")
    idp.add_argument("--out", help="identified model file (default next to the CSV)")
    idp.add_argument("--holdout-every", type=int, default=5, help="hold out every K-th row")
    idp.add_argument("--smr-guess-mm", default="0,0,0", help="rough SMR offset on the flange")
    idp.set_defaults(func=_guarded(run_identify))
