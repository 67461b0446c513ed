"""Identification measurement files: CSV rows `j1_deg,…,jn_deg,x_mm,y_mm,z_mm`.

One row per pose: the joint angles read from the controller (deg, controller convention) and the
tracker's SMR position (mm, tracker frame). Blank lines and lines starting with `#` are skipped;
an optional first row may name the columns exactly as above.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from station.kinematics.errors import MeasurementFileError


def measurement_columns(n_joints: int) -> list[str]:
    """The expected column names for a robot with `n_joints` joints."""
    return [f"j{i + 1}_deg" for i in range(n_joints)] + ["x_mm", "y_mm", "z_mm"]


def parse_measurements(
    text: str, n_joints: int, source: str = "<text>"
) -> tuple[np.ndarray, np.ndarray]:
    """(controller joints in deg (N, n), tracker points in mm (N, 3)) from CSV text."""
    columns = measurement_columns(n_joints)
    rows: list[list[float]] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f.strip() for f in line.split(",")]
        if not rows and fields == columns:
            continue
        if len(fields) != len(columns):
            raise MeasurementFileError(
                f"{source}:{lineno}: expected {len(columns)} columns "
                f"({','.join(columns)}), got {len(fields)}"
            )
        values = []
        for name, field in zip(columns, fields, strict=True):
            try:
                value = float(field)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise MeasurementFileError(
                    f"{source}:{lineno}: {name}: expected a finite number, got {field!r}"
                )
            values.append(value)
        rows.append(values)
    if not rows:
        raise MeasurementFileError(f"{source}: no measurement rows")
    data = np.array(rows)
    return data[:, :n_joints], data[:, n_joints:]


def read_measurements(path: str | Path, n_joints: int) -> tuple[np.ndarray, np.ndarray]:
    """`parse_measurements` of a file; a missing file is a MeasurementFileError."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise MeasurementFileError(f"{path}: file not found") from None
    return parse_measurements(text, n_joints, str(path))


def format_measurements(Q_ctrl_deg: np.ndarray, P_t_mm: np.ndarray) -> str:
    """CSV text (with the header row) of joints (deg) and tracker points (mm)."""
    Q = np.asarray(Q_ctrl_deg, dtype=float)
    P = np.asarray(P_t_mm, dtype=float)
    lines = [",".join(measurement_columns(Q.shape[1]))]
    lines += [",".join(repr(float(v)) for v in (*q, *p)) for q, p in zip(Q, P, strict=True)]
    return "\n".join(lines) + "\n"
