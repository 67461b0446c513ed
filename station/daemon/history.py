"""The history queryables' answers, from the stores: (key below `history/<kind>/`, payload)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from station.api.keys import HISTORY_LIMIT_DEFAULT, HISTORY_LIMIT_MAX
from station.quality.studies import StudyStore
from station.store.calibrations import CalibrationStore
from station.store.results import ResultStore

Rows = list[tuple[str, dict[str, Any]]]
EVERYTHING = ("**", "*", "")


@dataclass(frozen=True)
class Page:
    """One page of `history/results`: the newest `limit` results stored before the result
    `before` (None: the newest of all)."""

    limit: int = HISTORY_LIMIT_DEFAULT
    before: str | None = None


def page_of(parameters: Mapping[str, str]) -> Page:
    """The page a selector's parameters ask for (`limit`, `before`; others are refused):
    ValueError naming the parameter. Parameters starting with `_` are Zenoh's own (`_anyke`,
    which a querier accepting replies on any key sends; `_time`) and are not ours to judge."""
    unknown = sorted(k for k in set(parameters) - {"limit", "before"} if not k.startswith("_"))
    if unknown:
        raise ValueError(f"history/results: unknown parameter {unknown[0]!r} (limit, before)")
    text = parameters.get("limit")
    if text is not None and not (text.isdigit() and 1 <= int(text) <= HISTORY_LIMIT_MAX):
        raise ValueError(f"parameter limit: an integer 1..{HISTORY_LIMIT_MAX}, got {text!r}")
    before = parameters.get("before")
    if before == "":
        raise ValueError("parameter before: a result id, got ''")
    return Page(HISTORY_LIMIT_DEFAULT if text is None else int(text), before)


def results_history(results: ResultStore, rest: str, page: Page = Page()) -> Rows:
    """`<body_id>/<result_id>` rows, newest first, of one body (`rest` starts with its id) or
    of all; one page of them (`page`)."""
    body = rest.split("/", 1)[0]
    try:
        rows = results.history(None if body in EVERYTHING else body, page.limit, page.before)
    except KeyError:
        raise ValueError(f"parameter before: no stored result {page.before!r}") from None
    return [(f"{r.body_id}/{r.result_id}", r.payload) for r in rows]


def calibration_history(calibrations: CalibrationStore, rest: str) -> Rows:
    """`<robot>/<cal_id>` rows, one per calibration and robot: the summary and that robot's
    transforms (without the raw events)."""
    robot = rest.split("/", 1)[0]
    records = calibrations.history(None if robot in EVERYTHING else robot)
    out = []
    for rec in records:
        for r in rec.robots:
            if robot in EVERYTHING or r == robot:
                data = rec.record.get("robots", {}).get(r, {})
                out.append((f"{r}/{rec.id}", {**rec.summary(), "robot": r, "data": data}))
    return out


def studies_history(studies: StudyStore, rest: str) -> Rows:
    """`<study_id>` rows, newest first: the whole study records."""
    sid = rest.split("/", 1)[0]
    return [(r["study_id"], r) for r in studies.history(None if sid in EVERYTHING else sid)]
