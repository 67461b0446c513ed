"""Draw another realistic world: the same cell and magnitudes, other truth values.

Run: .venv/bin/python -m bench.draw_world --seed 4711 [--base config/sim/world.toml]
     [--out config/sim/world_b.toml]

Takes the base world file as text (its comments, the magnitudes and sources, stay), sets its
`seed` (which draws the per-joint transmission harmonics, thermal zero drifts, instrument and
artefact deviations at load) and redraws every explicit per-robot truth value below from that
seed, with the spreads the base file's comments state: installation, link errors, zero offsets,
rod, pin and sensor build errors, and the true link masses against the catalogue. Values whose
spread is not one of these (designs, stiffness, noise figures) are copied unchanged.

Each robot's `sensor_truth` (the unit's true camera, distortion and laser planes) is drawn with
the tolerances of bench/bench_sensor_calibration.py's `perturbed_sensor` from its own stream
(seed, 15), so that adding it leaves every other draw of a seed unchanged. `--sensors-only`
redraws only those lines (how config/sim/world.toml's were written, with its seed 2009).
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np

from bench.bench_sensor_calibration import perturbed_sensor
from station.vision.sensor import load_sensor_model

ROOT = Path(__file__).resolve().parents[1]
# Catalogue masses of config/robots/up50n.toml (S, L, U, R, B, T; S carries none).
CATALOGUE_MASSES_KG = (0.0, 40.0, 38.0, 10.0, 4.0, 8.0)
# The real robot's masses differ from the catalogue by 10-25 % per link, either sign.
MASS_DEVIATION = (0.10, 0.25)


def _pose(rng: np.random.Generator, sigma_mm: float, sigma_deg: float) -> str:
    xyz = np.round(rng.normal(0, sigma_mm, 3), 4)
    rpy = np.round(rng.normal(0, sigma_deg, 3), 5)
    return f"{{ xyz_mm = {_vec(xyz)}, rpy_deg = {_vec(rpy)} }}"


def _vec(v) -> str:
    return "[" + ", ".join(repr(float(x)) for x in v) + "]"


def _link_errors(rng: np.random.Generator) -> str:
    """Six link errors: 1σ 0.5 mm and 0.025° per component, clipped at ±1 mm and ±0.05°."""
    rows = []
    for _ in range(6):
        d = np.clip(rng.normal(0, 0.5, 3), -1.0, 1.0).round(4)
        r = np.clip(rng.normal(0, 0.025, 3), -0.05, 0.05).round(5)
        rows.append("    " + _vec(np.r_[d, r]) + ",")
    return "[\n" + "\n".join(rows) + "\n]"


def draw_masses(rng: np.random.Generator) -> list[float]:
    """True link masses: the catalogue's, each off by 10-25 % with a random sign."""
    lo, hi = MASS_DEVIATION
    out = []
    for m in CATALOGUE_MASSES_KG:
        f = rng.uniform(lo, hi) * rng.choice([-1.0, 1.0])
        out.append(round(float(m * (1.0 + f)), 2))
    return out


def draw_sensor_truth(rng: np.random.Generator, nominal_file: Path) -> str:
    """One unit's `sensor_truth` inline table: the nominal sensor perturbed within tolerance."""
    c = perturbed_sensor(load_sensor_model(nominal_file), rng).model_dump()
    cam = c["camera"]
    keys = ("fx_px", "fy_px", "cx_px", "cy_px", "k1", "k2", "p1", "p2", "k3")
    fields = [f"{k} = {round(float(cam[k]), 9)!r}" for k in keys]
    planes = [
        f'{{ name = "{p["name"]}", normal = {_vec(np.round(p["normal"], 9))}, '
        f"offset_mm = {round(float(p['offset_mm']), 6)!r} }}"
        for p in c["lasers"]
    ]
    return "{ " + ", ".join(fields) + ", lasers = [" + ", ".join(planes) + "] }"


def redraw_sensors(text: str, seed: int, base_dir: Path) -> str:
    """`text` with each robot's `sensor_truth` drawn anew from the stream (seed, 15); a robot
    without one gets it after its `sensor_file` line."""
    rng = np.random.default_rng([seed, 15])
    out, sensor_file = [], None
    for line in text.splitlines():
        m = re.match(r"^(\w+) = (.*)$", line)
        if m and m.group(1) == "sensor_truth":
            continue
        out.append(line)
        if m and m.group(1) == "sensor_file":
            sensor_file = base_dir / m.group(2).strip('"')
            out.append(f"sensor_truth = {draw_sensor_truth(rng, sensor_file)}")
    return "\n".join(out) + "\n"


def redraw(text: str, seed: int, base_dir: Path = ROOT / "config/sim") -> str:
    """The world file `text` with its seed and per-robot truth values drawn anew from `seed`
    (`base_dir`: where the file's relative paths start)."""
    rng = np.random.default_rng(seed)
    masses = _vec(draw_masses(rng))
    draws: dict[str, Callable[[], str]] = {
        # Installation: within a few mm and a few hundredths of a degree of the drawing.
        "H_w_b_error": lambda: _pose(rng, 1.5, 0.025),
        "link_errors": lambda: _link_errors(rng),
        # Encoder mastering: 1σ 0.015°, clipped at ±0.03°.
        "joint_zero_offsets_deg": lambda: _vec(
            np.clip(rng.normal(0, 0.015, 6), -0.03, 0.03).round(5)
        ),
        # Rod machined within 0.05 mm; its pin hole against the flange likewise.
        "H_f_k_error": lambda: _pose(rng, 0.025, 0.01),
        "H_f_pin_error": lambda: _pose(rng, 0.025, 0.007),
        # The sensor's own build deviation from its drawing (about 1 mm, 0.15°).
        "H_k_s_error": lambda: _pose(rng, 1.0, 0.15),
        "link_masses_kg": lambda: masses,
    }
    out, lines, i, section = [], text.splitlines(), 0, ""
    while i < len(lines):
        line = lines[i]
        if line.startswith("["):
            section = line
        m = re.match(r"^(\w+) = (.*)$", line)
        if m and m.group(1) == "seed" and not section:
            out.append(f"seed = {seed}")
        elif m and m.group(1) in draws and section == "[[robots]]":
            if m.group(2) == "[":  # a multi-line array: skip to its closing bracket
                while lines[i] != "]":
                    i += 1
            out.append(f"{m.group(1)} = {draws[m.group(1)]()}")
        else:
            out.append(line)
        i += 1
    return redraw_sensors("\n".join(out) + "\n", seed, base_dir)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--base", type=Path, default=ROOT / "config/sim/world.toml")
    p.add_argument("--out", type=Path, default=ROOT / "config/sim/world_b.toml")
    p.add_argument("--sensors-only", action="store_true", help="redraw only sensor_truth")
    args = p.parse_args()
    if args.sensors_only:
        text = redraw_sensors(args.base.read_text(), args.seed, args.base.parent)
        args.out.write_text(text)
        print(f"wrote {args.out}")
        return
    text = redraw(args.base.read_text(), args.seed, args.base.parent)
    header = (
        f"# SECOND REALISTIC WORLD: drawn by bench/draw_world.py --seed {args.seed} from "
        f"{args.base.name}; do not edit by hand.\n"
    )
    args.out.write_text(header + text)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
