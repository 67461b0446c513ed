"""Which robots hold shared collision zones during a calibration, kept on disk so that a
daemon killed mid-calibration knows after its restart which robots may stand in a zone
(station.calibration.zones; docs/zenoh-api.md "The fault state").

The file (`<state_dir>/zones_held.json`) is `{"schema": 1, "held": {robot: [zone, ...]}}`,
written whole to a temporary file and renamed over the old one on every take and give, and
removed when no robot holds a zone.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

SCHEMA = 1


class ZoneJournal:
    """The zone holdings of calibration runs at `path` (see the module docstring)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def load(self) -> dict[str, list[str]]:
        """Robot -> the zones it held when last written ({} without a file); ValueError naming
        the file and what is wrong with it."""
        try:
            data = json.loads(self.path.read_text())
        except FileNotFoundError:
            return {}
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"zone journal {self.path}: {exc}") from None
        held = data.get("held") if isinstance(data, dict) else None
        if not isinstance(held, dict) or data.get("schema") != SCHEMA:
            raise ValueError(f"zone journal {self.path}: expected schema {SCHEMA} with `held`")
        lists = (isinstance(z, list) and all(isinstance(n, str) for n in z) for z in held.values())
        if not all(lists):
            raise ValueError(f"zone journal {self.path}: `held` maps robots to lists of zones")
        return {str(robot): list(zones) for robot, zones in held.items() if zones}

    def save(self, held: Mapping[str, Sequence[str]]) -> None:
        """Write the holdings (robots holding nothing are left out; none: the file goes)."""
        kept = {robot: sorted(zones) for robot, zones in sorted(held.items()) if zones}
        if not kept:
            self.path.unlink(missing_ok=True)
            return
        tmp = self.path.with_suffix(".tmp")
        with open(tmp, "w") as f:
            json.dump({"schema": SCHEMA, "held": kept}, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
