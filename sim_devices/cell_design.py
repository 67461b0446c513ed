"""Design data of the simulated cell: the sim body's feature list (its CAD nominal).

`python -m sim_devices.cell_design features --out config/features.toml` writes the feature list of
the simulated body type: 69 features (holes and surface points) over both sides, front and rear,
split over the four robots, with the paper's features 7, 62 and 66 at the CMM coordinates of its
tables 4-5. Deterministic (fixed seed), so the committed file can be regenerated and compared.
Postures are made from this list by `station.tools.offline_programming` (IK on the nominal
robot model).

Body frame W: x from the front of the body to the rear, y to the right, z up (mm).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from station.toml_out import toml_document

SEED = 2009
FEATURE_COUNT = 69
# Upper-body features per robot, chosen so that with the paper's three features every robot has
# 17 or 18 features (r2 gets feature 7, r3 features 62 and 66).
UPPER_COUNT = {"r1": 5, "r2": 4, "r3": 3, "r4": 6}

# The paper's features at the CMM coordinates of tables 4-5 (mm, W); normals are our design.
PAPER_FEATURES = {
    7: ("r2", (2532.52, -558.73, 1178.06), (0.0, -0.5, 0.866), "hole", 12.0),
    62: ("r3", (175.44, 499.91, 704.54), (0.0, 0.0, 1.0), "hole", 10.0),
    66: ("r3", (1046.95, 589.35, 1111.82), (0.0, 0.5, 0.866), "hole", 16.0),
}


@dataclass(frozen=True)
class Region:
    """A patch of the body where features are placed: ranges in W and a base normal."""

    robot: str
    x_mm: tuple[float, float]
    y_mm: tuple[float, float]
    z_mm: tuple[float, float]
    normal: tuple[float, float, float]
    count: int


def regions() -> list[Region]:
    """Body regions per robot: r1 left front, r2 left rear, r3 right front, r4 right rear."""
    out = []
    for side, (front, rear) in ((-1, ("r1", "r2")), (1, ("r3", "r4"))):
        for robot, xs in ((front, (350.0, 2050.0)), (rear, (2150.0, 3900.0))):
            upper_count = UPPER_COUNT[robot]
            out += [
                Region(robot, xs, (side * 880.0, side * 880.0), (450.0, 950.0), (0, side, 0), 6),
                Region(
                    robot,
                    xs,
                    (side * 845.0, side * 845.0),
                    (260.0, 300.0),
                    (0, side * 0.94, -0.342),
                    3,
                ),
                Region(
                    robot,
                    xs,
                    (side * 560.0, side * 680.0),
                    (1150.0, 1300.0),
                    (0, side * 0.5, 0.866),
                    upper_count,
                ),
            ]
        out.append(
            Region(
                front, (120.0, 450.0), (side * 400.0, side * 620.0), (650.0, 720.0), (0, 0, 1), 3
            )
        )
        out.append(
            Region(
                rear, (3950.0, 4300.0), (side * 400.0, side * 620.0), (820.0, 880.0), (0, 0, 1), 3
            )
        )
    return out


def tilt(normal: np.ndarray, rng: np.random.Generator, max_deg: float) -> np.ndarray:
    """The normal tilted by a random angle up to max_deg about a random perpendicular axis."""
    n = normal / np.linalg.norm(normal)
    axis = np.cross(n, rng.normal(size=3))
    axis /= np.linalg.norm(axis)
    a = np.radians(rng.uniform(0, max_deg))
    return n * np.cos(a) + np.cross(axis, n) * np.sin(a)


def design_features() -> list[dict[str, object]]:
    """The 69 features of the sim body, ids 1..69, with robot and posture numbers."""
    rng = np.random.default_rng(SEED)
    generated = []
    for region in regions():
        xs = np.linspace(*region.x_mm, region.count + 2)[1:-1]
        for x in xs:
            p = np.array(
                [
                    x + rng.uniform(-60, 60),
                    rng.uniform(*sorted(region.y_mm)),
                    rng.uniform(*sorted(region.z_mm)),
                ]
            )
            n = tilt(np.array(region.normal, float), rng, 8.0)
            kind = "surface" if rng.uniform() < 0.2 else "hole"
            generated.append(
                (region.robot, p, n, kind, float(rng.choice([6, 8, 10, 12, 16, 20, 25])))
            )
    ids = [i for i in range(1, FEATURE_COUNT + 1) if i not in PAPER_FEATURES]
    if len(generated) != len(ids):
        raise RuntimeError(f"regions give {len(generated)} features, need {len(ids)}")
    rows: list[tuple[int, str, np.ndarray, np.ndarray, str, float]] = [
        (fid, g[0], g[1], g[2], g[3], g[4]) for fid, g in zip(ids, generated, strict=True)
    ]
    for fid, (robot, p, n, kind, dia) in PAPER_FEATURES.items():
        rows.append((fid, robot, np.array(p), np.array(n) / np.linalg.norm(n), kind, dia))
    rows.sort(key=lambda r: r[0])
    postures: dict[str, int] = {}
    features = []
    for fid, robot, p, n, kind, dia in rows:
        postures[robot] = postures.get(robot, 0) + 1
        features.append(
            {
                "id": fid,
                "name": f"F{fid:03d}",
                "kind": kind,
                "nominal_mm": [round(float(v), 2) for v in p],
                "normal": [round(float(v), 6) for v in n / np.linalg.norm(n)],
                "diameter_mm": dia if kind == "hole" else None,
                "tolerance_mm": 1.0,
                "normal_tolerance_mm": 0.7 if kind == "hole" else 1.0,
                "robot": robot,
                "posture": postures[robot],
            }
        )
    return features


def write_features(path: Path) -> None:
    header = (
        "Feature list of the simulated body type (CAD nominal in the body frame W, mm).\n"
        "Generated by `python -m sim_devices.cell_design features --out config/features.toml`;\n"
        "features 7, 62 and 66 sit at the CMM coordinates of the paper's tables 4-5.\n"
        "W: x front to rear, y to the right, z up. normal: outward unit normal in W.\n"
        "tolerance_mm: ± limit of the 3D deviation (holes) or of the deviation (surface points);\n"
        "normal_tolerance_mm: ± limit of the deviation along the normal. posture: the number\n"
        "of the robot program's posture that measures the feature."
    )
    text = toml_document(
        header, {"schema_version": 1, "body_type": "sim-biw-1"}, [("features", design_features())]
    )
    path.write_text(text)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m sim_devices.cell_design")
    sub = parser.add_subparsers(dest="what", required=True)
    feat = sub.add_parser("features", help="write the sim body's feature list")
    feat.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    write_features(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
