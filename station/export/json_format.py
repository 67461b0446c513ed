"""JSON export: `{"schema": 1, "results": [<result payload>, ...]}`, oldest first, indented."""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from typing import Any

from station.export.common import chronological


def to_json(results: Iterable[Mapping[str, Any]]) -> str:
    """The results as one JSON document (payloads unchanged, keys sorted), newline-terminated."""
    doc = {"schema": 1, "results": chronological(results)}
    return json.dumps(doc, indent=2, sort_keys=True, allow_nan=False) + "\n"
