"""The picture of a calibration prompt: a name derived from the prompt's action.

`picture_name({"do": "place_smr", "location": ["fiducial", "2"]})` is
"place_smr-fiducial-2": the action's `do` and its other values in order, lists flattened,
`points` left out (a count does not change the picture). station-hmi ships one drawing per name
(`station/hmi/static/pictures/<name>.svg`, drawn by `python -m station.hmi.pictures`).
"""

from __future__ import annotations

import re
from typing import Any

_UNSAFE = re.compile(r"[^A-Za-z0-9_]")
LEFT_OUT = ("do", "points")


def picture_name(action: dict[str, Any]) -> str:
    """The picture name of an action (letters, digits, `_`, parts joined by `-`)."""
    if "do" not in action:
        raise ValueError(f"prompt action without 'do': {action!r}")
    parts = [action["do"]]
    for key, value in action.items():
        if key not in LEFT_OUT:
            parts.extend(value if isinstance(value, list | tuple) else [value])
    return "-".join(_UNSAFE.sub("_", str(p)) for p in parts)
