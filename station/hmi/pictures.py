"""Draw the calibration prompts' pictures (SVG) from the cell geometry of a station config.

    python -m station.hmi.pictures [--config config/station.toml] [--out DIR]

Default DIR: station/hmi/static/pictures. One drawing per picture name
(`station.calibration.pictures.picture_name`) of every action the calibration procedures can
prompt for this cell. Left: the cell from above (W frame, x to the right, y up, mm scaled to
fit): the body outline around the feature nominals, the fixture's fiducial nests, each robot
beside the body at the middle of its features; what the step is about is drawn in orange.
Right: the artefact of the step (the target's nests and spheres and the sphere plate from the
certificates, the key interface, the rod with a tool, the sensor over the ChArUco board of the
boards file). The committed files are these drawings
for config/station.toml (tests/unit/test_hmi_pictures.py checks they are current); after
changing the cell, run this again.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

import numpy as np

from station.calibration.artefact_config import ArtefactConfig, load_artefacts
from station.calibration.pictures import picture_name
from station.calibration.sensor_procedure import mount_action
from station.config import load_station_config
from station.features import load_features
from station.sensorcal.board import CharucoSection, load_board

HERE = Path(__file__).resolve().parent
OUT = HERE / "static" / "pictures"
ROOT_CONFIG = HERE.parents[1] / "config" / "station.toml"  # the repository's cell
W, H, SPLIT = 520, 300, 320  # px: the drawing, and where the artefact panel starts
HOT, INK, FAINT = "#e8710a", "#333333", "#b0b6bf"
KEY_OWNERS = ("sensor", "target", "rod")
KEY_SURFACES = ("face", "pin", "keyway_left", "keyway_right")
TOOLS = ("sensor", "target")


@dataclass(frozen=True)
class Cell:
    """What the drawings show, in mm: W frame for the cell, G/P frames for the artefacts."""

    robots: dict[str, tuple[float, float]]  # beside the body, x, y in W
    body: tuple[float, float, float, float]  # x0, y0, x1, y1 of the outline in W
    fiducials: list[tuple[float, float]]  # x, y in W
    nests: list[tuple[float, float]]  # target nests, x, y in G
    spheres: list[tuple[float, float]]  # target spheres, x, y in G
    plate: list[tuple[float, float]]  # sphere plate centres, x, y in P
    board: CharucoSection | None  # the sensor calibration's board (None: no boards_file)


def load_cell(config_path: Path) -> Cell:
    """The drawn geometry of a station config (its features and artefacts files)."""
    config = load_station_config(config_path)
    base = config_path.parent
    features = load_features(base / config.features_file)
    art: ArtefactConfig = load_artefacts(base / config.artefacts_file)
    xy = np.array([f.nominal_mm[:2] for f in features.features])
    x0, y0 = xy.min(axis=0) - 150.0
    x1, y1 = xy.max(axis=0) + 150.0
    robots = {}
    for robot in config.robots:
        own = np.array([f.nominal_mm[:2] for f in features.for_robot(robot.name)])
        mx, my = own.mean(axis=0) if len(own) else ((x0 + x1) / 2, 0.0)
        robots[robot.name] = (float(mx), float(y1 + 700.0 if my >= 0 else y0 - 700.0))
    return Cell(
        robots=robots,
        body=(float(x0), float(y0), float(x1), float(y1)),
        fiducials=[(p[0], p[1]) for p in art.fixture.fiducials_w_mm],
        nests=[(p[0], p[1]) for p in art.target.nests_g_mm],
        spheres=[(p[0], p[1]) for p in art.target.spheres_g_mm],
        plate=[(p[0], p[1]) for p in art.sphere_plate.centers_p_mm],
        board=load_board(base / config.boards_file) if config.boards_file else None,
    )


def actions(cell: Cell) -> Iterator[dict[str, Any]]:
    """Every action a calibration procedure (method 1, 2, 2c, sensor) can prompt for in this
    cell (the sensor method's only where the cell has a board)."""
    for i in range(len(cell.fiducials)):
        yield {"do": "place_smr", "location": ["fiducial", str(i)]}
    for j in range(len(cell.nests)):
        yield {"do": "place_smr", "location": ["target_nest", str(j)]}
        yield {"do": "probe", "artefact": ["target_smr", str(j)]}
    for i in range(len(cell.spheres)):
        yield {"do": "probe", "artefact": ["target_sphere", str(i)]}
    for i in range(len(cell.plate)):
        yield {"do": "probe", "artefact": ["plate_sphere", str(i)]}
    for owner in KEY_OWNERS:
        for surface in KEY_SURFACES:
            yield {"do": "probe", "artefact": ["key", owner, surface]}
    yield {"do": "target_to_bench"}
    for robot in cell.robots:
        yield {"do": "place_smr", "location": ["flange", robot]}
        yield {"do": "move_arm", "robot": robot}
        yield {"do": "sensor_to_bench", "robot": robot}
        yield {"do": "target_on_stand", "robot": robot}
        for tool in TOOLS:
            yield {"do": "mount", "robot": robot, "tool": tool}
        if cell.board is not None:
            yield mount_action(robot)


def _el(tag: str, text: str = "", **attrs: Any) -> str:
    a = " ".join(f'{k.rstrip("_").replace("_", "-")}="{v}"' for k, v in attrs.items())
    return f"<{tag} {a}>{escape(text)}</{tag}>" if text else f"<{tag} {a}/>"


class _Fit:
    """mm (x right, y up) to px inside a box."""

    def __init__(self, pts: np.ndarray, box: tuple[float, float, float, float]) -> None:
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        bx, by, bw, bh = box
        self.k = min(bw / max(hi[0] - lo[0], 1e-9), bh / max(hi[1] - lo[1], 1e-9))
        self.cx, self.cy = (lo + hi) / 2
        self.ox, self.oy = bx + bw / 2, by + bh / 2

    def __call__(self, x: float, y: float) -> tuple[float, float]:
        return (
            round(self.ox + (x - self.cx) * self.k, 1),
            round(self.oy - (y - self.cy) * self.k, 1),
        )


def _cell_view(cell: Cell, hot_fiducial: int | None, hot_robot: str | None, extra: str) -> str:
    """The cell from above; `extra`: "arm", "bench" or "stand" drawn beside the hot robot."""
    x0, y0, x1, y1 = cell.body
    pts = np.array([[x0, y0], [x1, y1], *cell.robots.values()])
    f = _Fit(pts, (30, 56, SPLIT - 70, H - 100))
    out = [_el("text", "cell from above (x →, y ↑)", x=10, y=H - 10, fill=FAINT, font_size=11)]
    (ax, ay), (bx, by) = f(x0, y1), f(x1, y0)
    nose = (bx - ax) * 0.08
    body = [(ax + nose, ay), (bx, ay), (bx, by), (ax + nose, by), (ax, by - nose), (ax, ay + nose)]
    out.append(
        _el(
            "polygon",
            points=" ".join(f"{p[0]:.1f},{p[1]:.1f}" for p in body),
            fill="#eef1f5",
            stroke=FAINT,
            stroke_width=1.5,
        )
    )
    out.append(_el("text", "body", x=(ax + bx) / 2, y=(ay + by) / 2 + 4, fill=FAINT,
                   font_size=12, text_anchor="middle"))  # fmt: skip
    for i, (x, y) in enumerate(cell.fiducials):
        px, py = f(x, y)
        hot = i == hot_fiducial
        colour = HOT if hot else INK
        out.append(_el("rect", x=px - 4, y=py - 4, width=8, height=8, fill=colour))
        if hot:
            out.append(_el("circle", cx=px, cy=py, r=11, fill="none", stroke=HOT, stroke_width=2.5))
        out.append(_el("text", f"F{i + 1}", x=px + 7, y=py - 7, fill=colour, font_size=11,
                       font_weight="bold" if hot else "normal"))  # fmt: skip
    for name, (x, y) in cell.robots.items():
        px, py = f(x, y)
        hot = name == hot_robot
        colour = HOT if hot else INK
        reach = 18 if y > 0 else -18
        out.append(_el("circle", cx=px, cy=py, r=12, fill="white", stroke=colour, stroke_width=2.5))
        out.append(_el("line", x1=px, y1=py, x2=px, y2=py + reach, stroke=colour, stroke_width=4,
                       stroke_linecap="round"))  # fmt: skip
        out.append(_el("text", name, x=px - 16, y=py + 4, fill=colour, font_size=12,
                       text_anchor="end", font_weight="bold" if hot else "normal"))  # fmt: skip
        if hot and extra:
            sx = px + 34
            if extra == "arm":
                out.append(_el("circle", cx=sx, cy=py, r=6, fill=HOT))
                out.append(_el("polyline", points=f"{sx},{py} {sx + 12},{py - 14} {sx + 22},{py}",
                               fill="none", stroke=HOT, stroke_width=3))  # fmt: skip
                out.append(_el("text", "arm", x=sx + 28, y=py + 4, fill=HOT, font_size=11))
            elif extra == "bench":
                out.append(_el("rect", x=sx, y=py - 8, width=34, height=16, fill="none",
                               stroke=HOT, stroke_width=2))  # fmt: skip
                out.append(_el("text", "bench", x=sx + 40, y=py + 4, fill=HOT, font_size=11))
            elif extra == "board":
                out.append(_el("rect", x=sx, y=py - 8, width=34, height=16, fill="none",
                               stroke=HOT, stroke_width=2))  # fmt: skip
                for k in range(4):  # the board's squares on the bench
                    out.append(_el("rect", x=sx + 5 + 6 * k, y=py - 3 - 3 * (k % 2), width=6,
                                   height=6, fill=HOT))  # fmt: skip
                out.append(_el("text", "board", x=sx + 17, y=py + (24 if y < 0 else -14),
                               fill=HOT, font_size=11, text_anchor="middle"))  # fmt: skip
            elif extra == "stand":
                out.append(_el("rect", x=px - 5, y=py + reach * 1.6 - 5, width=10, height=10,
                               fill=HOT))  # fmt: skip
                out.append(_el("text", "stand", x=px + 10, y=py + reach * 1.6 + 4, fill=HOT,
                               font_size=11))  # fmt: skip
    return "".join(out)


def _target(cell: Cell, hot_nest: int | None, hot_sphere: int | None, smr: bool) -> str:
    """The target from the front (G, x →, y ↑): nests N1… and spheres; the hot one orange."""
    pts = np.array([*cell.nests, *cell.spheres])
    f = _Fit(pts, (SPLIT + 35, 80, W - SPLIT - 70, H - 160))
    x0, y0 = f(*pts.min(axis=0))
    x1, y1 = f(*pts.max(axis=0))
    out = [_el("rect", x=x0 - 18, y=y1 - 18, width=x1 - x0 + 36, height=y0 - y1 + 36, rx=6,
               fill="#eef1f5", stroke=INK, stroke_width=1.5)]  # fmt: skip
    for i, (x, y) in enumerate(cell.spheres):
        px, py = f(x, y)
        colour = HOT if i == hot_sphere else INK
        out.append(_el("circle", cx=px, cy=py, r=6, fill=colour))
        out.append(_el("text", f"S{i + 1}", x=px + 8, y=py + 12, fill=colour, font_size=10))
    for j, (x, y) in enumerate(cell.nests):
        px, py = f(x, y)
        hot = j == hot_nest
        colour = HOT if hot else INK
        out.append(_el("circle", cx=px, cy=py, r=8, fill="none", stroke=colour, stroke_width=2))
        if hot and smr:
            out.append(_el("circle", cx=px, cy=py, r=5, fill=HOT))
        out.append(_el("text", f"N{j + 1}", x=px, y=py - 12, fill=colour, font_size=11,
                       text_anchor="middle", font_weight="bold" if hot else "normal"))  # fmt: skip
    return "".join(out)


def _plate(cell: Cell, hot: int | None) -> str:
    """The sphere plate from the front (P), the hot sphere orange."""
    f = _Fit(np.array(cell.plate), (SPLIT + 60, 100, W - SPLIT - 120, H - 200))
    out = []
    pts = [f(x, y) for x, y in cell.plate]
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    out.append(_el("rect", x=min(xs) - 25, y=min(ys) - 25, width=max(xs) - min(xs) + 50,
                   height=max(ys) - min(ys) + 50, rx=4, fill="#eef1f5", stroke=INK))  # fmt: skip
    for i, (px, py) in enumerate(pts):
        colour = HOT if i == hot else INK
        out.append(_el("circle", cx=px, cy=py, r=9, fill=colour))
        out.append(_el("text", f"S{i + 1}", x=px, y=py - 14, fill=colour, font_size=11,
                       text_anchor="middle"))  # fmt: skip
    return "".join(out)


def _key(surface: str) -> str:
    """The key interface from the front: mating face, pin hole, keyway with its two walls."""
    cx, cy, r = SPLIT + (W - SPLIT) / 2, H / 2, 62
    face = HOT if surface == "face" else INK
    out = [_el("circle", cx=cx, cy=cy, r=r, fill="#fde7d3" if surface == "face" else "#eef1f5",
               stroke=face, stroke_width=2.5)]  # fmt: skip
    out.append(_el("rect", x=cx + 16, y=cy - 8, width=36, height=16, fill="white", stroke=INK))
    walls = {"keyway_left": cy - 8, "keyway_right": cy + 8}
    for name, y in walls.items():
        if surface == name:
            out.append(_el("line", x1=cx + 16, y1=y, x2=cx + 52, y2=y, stroke=HOT, stroke_width=4))
    pin = HOT if surface == "pin" else INK
    out.append(_el("circle", cx=cx, cy=cy, r=9, fill="white", stroke=pin,
                   stroke_width=4 if surface == "pin" else 1.5))  # fmt: skip
    return "".join(out)


def _rod(tool: str) -> str:
    """A rod end with its key and the tool going onto it; "smr": the flange's SMR holder."""
    x, y = SPLIT + 40, H / 2
    out = [_el("rect", x=x, y=y - 7, width=70, height=14, fill=FAINT)]
    out.append(_el("rect", x=x + 70, y=y - 14, width=8, height=28, fill=INK))
    out.append(_el("text", "rod", x=x, y=y + 30, fill=INK, font_size=11))
    if tool == "smr":
        out.append(_el("rect", x=x + 40, y=y - 24, width=6, height=17, fill=INK))
        out.append(_el("circle", cx=x + 43, cy=y - 31, r=8, fill=HOT))
        out.append(_el("text", "SMR holder", x=x + 56, y=y - 36, fill=HOT, font_size=11))
        return "".join(out)
    tx = x + 96
    if tool == "sensor":
        out.append(_el("rect", x=tx, y=y - 22, width=44, height=44, rx=4, fill=HOT))
        out.append(_el("polygon", points=f"{tx + 22},{y + 22} {tx + 8},{y + 70} {tx + 36},{y + 70}",
                       fill="#fde7d3"))  # fmt: skip
    else:
        out.append(_el("rect", x=tx, y=y - 40, width=12, height=80, fill=HOT))
    out.append(_el("path", d=f"M{tx - 4},{y - 50} l-14,0 m4,-4 l-4,4 l4,4", fill="none",
                   stroke=HOT, stroke_width=2))  # fmt: skip
    return "".join(out)


def _board(board: CharucoSection) -> str:
    """The sensor on its rod above the ChArUco board on the bench (board from above: its
    squares, OpenCV's layout with the top-left square black, a marker in each white square)."""
    x, y = SPLIT + 30, 66
    out = [_el("rect", x=x, y=y - 6, width=60, height=12, fill=FAINT)]
    out.append(_el("rect", x=x + 60, y=y - 13, width=7, height=26, fill=INK))
    out.append(_el("text", "rod", x=x, y=y + 24, fill=INK, font_size=11))
    out.append(_el("rect", x=x + 67, y=y - 18, width=36, height=36, rx=4, fill=HOT))
    out.append(_el("text", "sensor", x=x + 110, y=y + 4, fill=HOT, font_size=11))
    bw, bh = board.size_mm
    m = board.margin_mm
    k = min((W - SPLIT - 60) / (bw + 2 * m), 110 / (bh + 2 * m))  # px per mm
    x0 = SPLIT + (W - SPLIT - (bw + 2 * m) * k) / 2
    y0 = H - 48 - (bh + 2 * m) * k
    out.append(_el("polygon", points=f"{x + 85},{y + 18} {x0 + m * k},{y0} "
                   f"{x0 + (bw + m) * k},{y0}", fill="#fde7d3"))  # fmt: skip
    out.append(_el("rect", x=SPLIT + 15, y=H - 48, width=W - SPLIT - 30, height=8, fill=FAINT))
    out.append(_el("rect", x=round(x0, 1), y=round(y0, 1), width=round((bw + 2 * m) * k, 1),
                   height=round((bh + 2 * m) * k, 1), fill="white", stroke=HOT,
                   stroke_width=2))  # fmt: skip
    s, inset = board.square_mm * k, (board.square_mm - board.marker_mm) / 2 * k
    for row in range(board.squares_y):
        for col in range(board.squares_x):
            sx, sy = x0 + (m * k) + col * s, y0 + (m * k) + row * s
            if (row + col) % 2 == 0:
                out.append(_el("rect", x=round(sx, 1), y=round(sy, 1), width=round(s, 1),
                               height=round(s, 1), fill=INK))  # fmt: skip
            else:
                out.append(_el("rect", x=round(sx + inset, 1), y=round(sy + inset, 1),
                               width=round(s - 2 * inset, 1), height=round(s - 2 * inset, 1),
                               fill="#8a9099"))  # fmt: skip
    label = f"board {board.squares_x} × {board.squares_y} × {board.square_mm:g} mm on the bench"
    out.append(_el("text", label, x=SPLIT + (W - SPLIT) / 2, y=H - 26, fill=INK, font_size=10,
                   text_anchor="middle"))  # fmt: skip
    return "".join(out)


def _bench(what: str, cell: Cell) -> str:
    """The calibration bench: the sensor with the sphere plate before it, or the target."""
    out = [_el("rect", x=SPLIT + 15, y=H - 70, width=W - SPLIT - 30, height=10, fill=FAINT)]
    if what == "sensor":
        out.append(_el("rect", x=SPLIT + 30, y=H - 120, width=40, height=50, rx=4, fill=HOT))
        out.append(_el("polygon", points=f"{SPLIT + 70},{H - 95} {SPLIT + 140},{H - 125} "
                       f"{SPLIT + 140},{H - 65}", fill="#fde7d3"))  # fmt: skip
        out.append(_el("rect", x=SPLIT + 140, y=H - 150, width=10, height=80, fill=INK))
        out.append(_el("text", "sensor", x=SPLIT + 30, y=H - 128, fill=HOT, font_size=11))
        out.append(_el("text", "sphere plate", x=SPLIT + 100, y=H - 156, fill=INK, font_size=11))
    else:
        out.append(_target(cell, None, None, False))
    return "".join(out)


def _post() -> str:
    """A fixture post with its tracker nest and the SMR seated in it."""
    x, y = SPLIT + (W - SPLIT) / 2, H - 60
    out = [_el("rect", x=x - 40, y=y, width=80, height=10, fill=FAINT)]
    out.append(_el("rect", x=x - 8, y=y - 120, width=16, height=120, fill=INK))
    out.append(_el("polygon", points=f"{x - 18},{y - 120} {x + 18},{y - 120} {x},{y - 138}",
                   fill=FAINT))  # fmt: skip
    out.append(_el("circle", cx=x, cy=y - 140, r=14, fill=HOT))
    out.append(_el("text", "SMR", x=x + 20, y=y - 150, fill=HOT, font_size=11))
    out.append(_el("text", "nest on the fixture post", x=x, y=y + 28, fill=INK, font_size=11,
                   text_anchor="middle"))  # fmt: skip
    return "".join(out)


def _arm() -> str:
    """The portable measuring arm with its probe."""
    x, y = SPLIT + 60, H - 60
    out = [_el("rect", x=x - 25, y=y, width=50, height=12, fill=INK)]
    out.append(_el("polyline", points=f"{x},{y} {x + 30},{y - 110} {x + 120},{y - 70}",
                   fill="none", stroke=HOT, stroke_width=8, stroke_linejoin="round"))  # fmt: skip
    out.append(_el("circle", cx=x + 30, cy=y - 110, r=7, fill=INK))
    out.append(_el("line", x1=x + 120, y1=y - 70, x2=x + 128, y2=y - 45, stroke=INK,
                   stroke_width=3))  # fmt: skip
    out.append(_el("circle", cx=x + 129, cy=y - 42, r=4, fill=INK))
    out.append(_el("text", "measuring arm", x=x - 25, y=y + 30, fill=INK, font_size=11))
    return "".join(out)


def _caption(text: str) -> str:
    return _el("text", text, x=10, y=22, fill=INK, font_size=15, font_weight="bold")


def draw(action: dict[str, Any], cell: Cell) -> str:
    """The SVG of one action."""
    do = action["do"]
    robot = action.get("robot")
    fiducial, extra, panel = None, "", ""
    if do == "place_smr":
        kind, arg = action["location"]
        if kind == "fiducial":
            fiducial = int(arg)
            caption = f"SMR into fixture fiducial nest F{fiducial + 1}"
            panel = _post()
        elif kind == "target_nest":
            caption = f"SMR into target nest N{int(arg) + 1}"
            panel = _target(cell, int(arg), None, True)
        else:
            robot = arg
            caption = f"SMR into the flange holder of {robot}"
            panel = _rod("smr")
    elif do == "probe":
        kind, *args = action["artefact"]
        if kind == "key":
            owner, surface = args
            caption = f"probe the {owner} key: {surface.replace('_', ' ')}"
            panel = _key(surface)
        elif kind == "plate_sphere":
            caption = f"probe plate sphere S{int(args[0]) + 1}"
            panel = _plate(cell, int(args[0]))
        elif kind == "target_sphere":
            caption = f"probe target sphere S{int(args[0]) + 1}"
            panel = _target(cell, None, int(args[0]), False)
        else:
            caption = f"probe the SMR in target nest N{int(args[0]) + 1}"
            panel = _target(cell, int(args[0]), None, True)
    elif do == "move_arm":
        caption, extra, panel = f"measuring arm to the site of {robot}", "arm", _arm()
    elif do == "sensor_to_bench":
        caption, extra, panel = f"sensor of {robot} onto the bench", "bench", _bench("sensor", cell)
    elif do == "target_to_bench":
        caption, panel = "target onto the bench", _bench("target", cell)
    elif do == "target_on_stand":
        caption, extra = f"target on its stand before {robot}", "stand"
        panel = _target(cell, None, None, False)
    elif do == "mount" and action.get("with") == "board_on_bench":
        if cell.board is None:
            raise ValueError(f"no board in this cell for the action {action!r}")
        caption, extra = f"sensor on the rod of {robot}, board on its bench", "board"
        panel = _board(cell.board)
    elif do == "mount":
        caption, panel = f"mount the {action['tool']} on the rod of {robot}", _rod(action["tool"])
    else:
        raise ValueError(f"no drawing for the action {action!r}")
    body = [
        _el("rect", x=0, y=0, width=W, height=H, fill="white"),
        _caption(caption),
        _cell_view(cell, fiducial, robot, extra),
        _el("line", x1=SPLIT, y1=40, x2=SPLIT, y2=H - 20, stroke="#e3e6ea"),
        panel,
    ]
    return (
        f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {W} {H}" width="{W}" '
        f'height="{H}" font-family="sans-serif">{"".join(body)}</svg>\n'
    )


def drawings(cell: Cell) -> dict[str, str]:
    """Picture name -> SVG for every action of the cell."""
    return {picture_name(a): draw(a, cell) for a in actions(cell)}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=ROOT_CONFIG)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    pictures = drawings(load_cell(args.config))
    args.out.mkdir(parents=True, exist_ok=True)
    for old in args.out.glob("*.svg"):
        if old.stem not in pictures:
            old.unlink()
    for name, svg in pictures.items():
        (args.out / f"{name}.svg").write_text(svg)
    print(f"{len(pictures)} pictures in {args.out}")


if __name__ == "__main__":
    main()
