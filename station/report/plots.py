"""The report's figures as PNG bytes (matplotlib, Agg canvas; no pyplot, no global state).

- `deviation_map`: the features on a top view (x–y in W) of the body, coloured by the share of
  the tolerance each one uses (the OK/NOK criterion of `station.measurement`: 1.0 is the limit).
- `study_figure`: Cg/Cgk and %GRR per characteristic of a gauge study.
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from station.quality.gauge import Study

RATIO_MAX = 1.5  # colour scale: 0 .. 1.5 × tolerance
CMAP = "RdYlGn_r"
NOK_EDGE, NM_COLOUR = "#000000", "#9a9a9a"


def _png(fig: Figure, dpi: int) -> bytes:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def tolerance_ratio(f: Mapping[str, Any]) -> float | None:
    """The share of its tolerance a measured feature uses (> 1: NOK), None if not measured:
    holes max(|d|/tolerance_mm, |d·n|/normal_tolerance_mm), surface points |d·n|/normal_tol."""
    if f.get("deviation_w_mm") is None or f.get("deviation_normal_mm") is None:
        return None
    r_n: float = abs(f["deviation_normal_mm"]) / f["normal_tolerance_mm"]
    if f["kind"] == "hole":
        r_d: float = float(np.linalg.norm(f["deviation_w_mm"])) / f["tolerance_mm"]
        return max(r_d, r_n)
    return r_n


def _outline(ax: Any, lo: np.ndarray, hi: np.ndarray) -> None:
    """A schematic top view of a car body spanning the features' extent (front at small x):
    the body, the greenhouse (windscreen to rear window) and the wheels."""
    length = hi[0] - lo[0]
    x0, x1 = lo[0] - 0.05 * length, hi[0] + 0.04 * length
    yc, half = (lo[1] + hi[1]) / 2, (hi[1] - lo[1]) / 2 + 0.012 * length
    u = np.linspace(0.0, 1.0, 200)
    front = np.sqrt(np.clip(1.0 - np.clip(1.0 - u / 0.09, 0, 1) ** 2, 0, 1))
    rear = np.sqrt(np.clip(1.0 - np.clip((u - 0.94) / 0.06, 0, 1) ** 2, 0, 1))
    hw = half * (0.55 + 0.45 * front) * (0.6 + 0.4 * rear)
    xs = x0 + u * (x1 - x0)
    ax.fill(
        np.r_[xs, xs[::-1]],
        np.r_[yc + hw, yc - hw[::-1]],
        fc="#eef1f5",
        ec="#5b6b7f",
        lw=1.6,
        zorder=0,
    )
    # greenhouse: windscreen at 30 %, rear window at 76 % of the length, narrower than the body
    gx = np.array([0.30, 0.40, 0.70, 0.76, 0.70, 0.40, 0.30])
    gy = np.array([0.55, 0.72, 0.72, 0.60, -0.72, -0.72, -0.55]) * half
    gx = np.r_[gx[:4], gx[3], gx[4:], gx[0]]
    gy = np.r_[gy[:4], -gy[3], gy[4:], gy[0]]
    ax.fill(x0 + gx * (x1 - x0), yc + gy, fc="#e1e6ed", ec="#93a1b3", lw=1.0, ls="--", zorder=0)
    for fu in (0.17, 0.80):
        for side in (1, -1):
            ax.add_patch(
                Rectangle(
                    (x0 + (fu - 0.055) * (x1 - x0), yc + side * half - (side < 0) * 0.05 * half),
                    0.11 * (x1 - x0),
                    0.05 * half,
                    fc="#b9c0c9",
                    ec="none",
                    zorder=-1,
                )
            )
    ax.annotate(
        "front",
        xy=(x0 - 0.01 * length, yc),
        xytext=(x0 + 0.06 * length, yc),
        ha="left",
        va="center",
        fontsize=9,
        color="#5b6b7f",
        arrowprops={"arrowstyle": "->", "color": "#5b6b7f"},
    )


# label offsets tried in turn (points): beside, above/below, diagonals, then further out
_OFFSETS = [(0, 9), (0, -9), (9, 0), (-9, 0), (8, 8), (-8, 8), (8, -8), (-8, -8)]
_OFFSETS += [(0, 17), (0, -17), (16, 0), (-16, 0), (14, 14), (-14, 14), (14, -14), (-14, -14)]


def _place_labels(
    ax: Any, fig: Figure, xy: np.ndarray, texts: list[str], sizes: list[float]
) -> list[tuple[float, float, str, str]]:
    """Greedy label placement in display space, largest labels first: for each point the first
    offset whose label box overlaps neither a marker nor a placed label (else the least
    overlapping one). Returns (dx, dy) in points and the alignment per label, in input order."""
    fig.canvas = FigureCanvasAgg(fig)
    pts = ax.transData.transform(xy)
    scale = fig.dpi / 72.0
    marker_r = 6.0 * scale
    placed: list[tuple[float, float, float, float]] = []

    def overlap(b: tuple[float, float, float, float]) -> float:
        x0, y0, x1, y1 = b
        o = 0.0
        for px_, py_ in pts:
            dx = max(x0 - px_, 0, px_ - x1)
            dy = max(y0 - py_, 0, py_ - y1)
            if dx < marker_r and dy < marker_r:
                o += (marker_r - dx) * (marker_r - dy)
        for a0, b0, a1, b1 in placed:
            w = min(x1, a1) - max(x0, a0)
            h = min(y1, b1) - max(y0, b0)
            if w > 0 and h > 0:
                o += 4 * w * h
        return o

    out: dict[int, tuple[float, float, str, str]] = {}
    for i in sorted(range(len(texts)), key=lambda i: -sizes[i] * len(texts[i])):
        (px_, py_), text = pts[i], texts[i]
        per_char = 0.74 if sizes[i] > 8.0 else 0.62  # the NOK labels are bold
        w, text_h = per_char * sizes[i] * scale * len(text), 1.05 * sizes[i] * scale
        best = None
        for dx, dy in _OFFSETS:
            cx, cy = px_ + dx * scale, py_ + dy * scale
            ha = "center" if dx == 0 else ("left" if dx > 0 else "right")
            va = "center" if dy == 0 else ("bottom" if dy > 0 else "top")
            bx0 = cx - w / 2 if ha == "center" else (cx if ha == "left" else cx - w)
            by0 = cy - text_h / 2 if va == "center" else (cy if va == "bottom" else cy - text_h)
            box = (bx0, by0, bx0 + w, by0 + text_h)
            o = overlap(box)
            if best is None or o < best[0]:
                best = (o, dx, dy, ha, va, box)
            if o == 0:
                break
        assert best is not None
        placed.append(best[5])
        out[i] = (best[1], best[2], best[3], best[4])
    return [out[i] for i in range(len(texts))]


MIN_MAP_SPAN_MM = 200.0  # the map's scale when the features lie close together (or only one)


def deviation_map(result: Mapping[str, Any], title: str) -> bytes:
    """PNG of the body's features on its top view (x–y, W), colour = tolerance share."""
    feats = result["features"]
    xy = np.array([f["nominal_w_mm"][:2] for f in feats], float)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    span = max(float(hi[0] - lo[0]), float(hi[1] - lo[1]), MIN_MAP_SPAN_MM)
    fig = Figure(figsize=(13.0, 6.6))
    ax = fig.add_axes((0.065, 0.13, 0.81, 0.78))
    cax = fig.add_axes((0.895, 0.16, 0.016, 0.70))
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlim(lo[0] - 0.08 * span, hi[0] + 0.06 * span)
    ax.set_ylim(lo[1] - 0.07 * span, hi[1] + 0.07 * span)
    _outline(ax, lo, hi)
    norm = Normalize(0.0, RATIO_MAX)
    for f, (x, y) in zip(feats, xy, strict=True):
        ratio = tolerance_ratio(f)
        marker = "o" if f["kind"] == "hole" else "s"
        if ratio is None:
            ax.scatter(x, y, s=70, marker=marker, fc="white", ec=NM_COLOUR, lw=1.5, zorder=3)
            ax.scatter(x, y, s=40, marker="x", c=NM_COLOUR, lw=1.5, zorder=4)
            continue
        nok = f["status"] == "NOK"
        ax.scatter(
            x,
            y,
            s=150 if nok else 75,
            marker=marker,
            c=[ratio],
            cmap=CMAP,
            norm=norm,
            ec=NOK_EDGE if nok else "#404040",
            lw=2.2 if nok else 0.6,
            zorder=5 if nok else 3,
        )
    texts = [
        f"{f['id']} NOK {100 * (tolerance_ratio(f) or 0):.0f} %"
        if f["status"] == "NOK"
        else f"{f['id']}"
        for f in feats
    ]
    sizes = [9.0 if f["status"] == "NOK" else 8.0 for f in feats]
    for f, (x, y), text, size, (dx, dy, ha, va) in zip(
        feats, xy, texts, sizes, _place_labels(ax, fig, xy, texts, sizes), strict=True
    ):
        nok = f["status"] == "NOK"
        ax.annotate(
            text,
            (x, y),
            xytext=(dx, dy),
            textcoords="offset points",
            ha=ha,
            va=va,
            fontsize=size,
            fontweight="bold" if nok else "normal",
            color="#b00000" if nok else "#222222",
            zorder=6,
        )
    ax.set_xlabel("x in W (mm), front → rear")
    ax.set_ylabel("y in W (mm), left ← → right")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_title(title, fontsize=12, loc="left")
    counts = {s: sum(f["status"] == s for f in feats) for s in ("OK", "NOK", "NOT_MEASURED")}
    fig.text(
        0.055,
        0.025,
        f"{counts['OK']} OK, {counts['NOK']} NOK, {counts['NOT_MEASURED']} not measured.   "
        "● hole   ■ surface point   ○ grey with ✕: not measured   black ring: NOK.   "
        "Top view from +z; the outline is schematic (it spans the features).",
        fontsize=9,
        color="#333333",
    )
    cb = fig.colorbar(ScalarMappable(norm, CMAP), cax=cax, extend="max")
    cb.set_label("share of tolerance used (1.0 = limit, > 1 NOK)")
    cb.ax.axhline(1.0, color="black", lw=1.5)
    return _png(fig, dpi=100)


QUANTITY_STYLE = {"X": ("#1f77b4", -0.3), "Y": ("#2ca02c", -0.1), "Z": ("#9467bd", 0.1)}
QUANTITY_STYLE["N"] = ("#e68a00", 0.3)


def study_figure(st: Study, title: str) -> bytes:
    """PNG: Cg (and Cgk where a reference was given; required ≥ 1.33) and %GRR (≤ 10 % good,
    ≤ 30 % conditional) per feature, one marker colour per characteristic quantity."""
    rows = [r for r in st.rows if r.type1 is not None and r.grr is not None]
    fig = Figure(figsize=(13.0, 6.4))
    ax_c, ax_g = fig.subplots(2, 1, sharex=True)
    by_q: dict[str, list[Any]] = {}
    for r in rows:
        by_q.setdefault(r.characteristic.rsplit(".", 1)[-1], []).append(r)
    for q, rs in by_q.items():
        colour, dx = QUANTITY_STYLE.get(q, ("#555555", 0.0))
        x = np.array([r.feature_id for r in rs], float) + dx
        ax_c.scatter(x, [r.type1.cg for r in rs], s=16, color=colour, label=f"Cg {q}")
        cgk = [(xi, r.type1.cgk) for xi, r in zip(x, rs, strict=True) if r.type1.cgk is not None]
        if cgk:
            ax_c.scatter(*zip(*cgk, strict=True), s=22, marker="x", color=colour, label=f"Cgk {q}")
        ax_g.scatter(x, [r.grr.pct_grr_tolerance for r in rs], s=16, color=colour, label=q)
    ax_c.axhline(1.33, color="#c03030", lw=1, ls="--")
    ax_c.text(0.995, 1.33, "1.33 ", transform=ax_c.get_yaxis_transform(), ha="right",
              va="bottom", fontsize=8, color="#c03030")  # fmt: skip
    for level, colour in ((10, "#2a8a2a"), (30, "#c03030")):
        ax_g.axhline(level, color=colour, lw=1, ls="--")
        ax_g.text(0.995, level, f"{level} % ", transform=ax_g.get_yaxis_transform(), ha="right",
                  va="bottom", fontsize=8, color=colour)  # fmt: skip
    ax_c.set_ylabel("Cg, Cgk")
    ax_g.set_ylabel("%GRR of tolerance (6·GRR/T)")
    ax_g.set_xlabel("feature id")
    tops = [r.type1.cg for r in rows] + [r.type1.cgk for r in rows if r.type1.cgk is not None]  # type: ignore[union-attr]  # rows: type1 set
    ax_c.set_ylim(0, 1.3 * max([1.33, *tops]))  # room for the legend above the points
    ax_g.set_ylim(bottom=0)
    ax_c.legend(fontsize=8, ncol=8, loc="upper left")
    for ax in (ax_c, ax_g):
        ax.grid(True, lw=0.3)
        ax.tick_params(labelsize=8)
    bad = sum(1 for r in rows if r.type1.cg < 1.33 or (r.type1.cgk or 2.0) < 1.33)  # type: ignore[union-attr, misc]  # rows: type1 set
    ax_c.set_title(
        f"{title}: {st.kind}, {st.runs} runs, {st.loads} load(s); {len(rows)} characteristics, "
        f"{bad} below 1.33, {len(st.rows) - len(rows)} without figures",
        fontsize=10,
        loc="left",
    )
    fig.tight_layout()
    return _png(fig, dpi=90)
