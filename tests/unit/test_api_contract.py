"""docs/zenoh-api.md against `station.api`: every key and field the page names exists in the
code and every key and top-level field of the code is on the page; no key string elsewhere."""

from __future__ import annotations

import re
import typing
from pathlib import Path

import pytest
import zenoh
from pydantic import BaseModel

from station.api import models
from station.api.codec import parse_command, parse_payload
from station.api.keys import COMMANDS, HISTORY_KINDS, StationKeys

ROOT = Path(__file__).resolve().parents[2]
DOC = (ROOT / "docs" / "zenoh-api.md").read_text()
K = StationKeys("<id>")
PUBLICATIONS: dict[str, tuple[type[BaseModel], ...]] = {
    K.state: (models.StatePublication,),
    K.progress: (models.FeatureProgress, models.CalibrationProgress),
    K.prompt: (models.PromptPublication,),
    K.results("<body_id>"): (),  # "the result (below)": the JSON block, checked on its own
    K.calibration("<robot>"): (models.CalibrationPublication,),
    K.alarm("<kind>", "<name>"): (models.SpcAlarm, models.DriftAlarm),
}


def code_keys() -> set[str]:
    keys = {K.command(c) for c in COMMANDS} | set(PUBLICATIONS) | {K.alive}
    return keys | {K.history(kind) for kind in HISTORY_KINDS}


def doc_keys() -> set[str]:
    return set(re.findall(r"`(station/<id>/[^`]*)`", DOC))


def as_expr(key: str) -> zenoh.KeyExpr:
    return zenoh.KeyExpr(re.sub(r"<[a-z_]+>", "x", key))


def names(cell: str) -> set[str]:
    """Field names a table cell spells: quoted words that are not a value (after `:`, `|`,
    `[`)."""
    out = set()
    for m in re.finditer(r'"(\w+)"', cell):
        before = cell[: m.start()].rstrip()
        if not before.endswith((":", "|", "[")):
            out.add(m.group(1))
    return out


def values(cell: str, field: str) -> set[str]:
    """The quoted alternatives after `"field":` (`"a" | "b"`)."""
    m = re.search(rf'"{field}":\s*((?:"\w+"\s*(?:\\\|)?\s*)+)', cell)
    assert m, f"no values of {field} in {cell}"
    return set(re.findall(r'"(\w+)"', m.group(1)))


def all_fields(model: type[BaseModel]) -> set[str]:
    """The model's field names and those of every model it nests."""
    out = set(model.model_fields)
    for info in model.model_fields.values():
        stack = [info.annotation]
        while stack:
            t = stack.pop()
            if isinstance(t, type) and issubclass(t, BaseModel):
                out |= all_fields(t)
            stack += typing.get_args(t)
    return out


def rows(first_cell_prefix: str) -> dict[str, list[str]]:
    out = {}
    for line in DOC.splitlines():
        if line.startswith(f"| `{first_cell_prefix}"):
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
            out[cells[0].strip("`")] = cells
    return out


def test_every_key_of_the_code_is_on_the_page_and_every_key_on_the_page_is_served():
    documented = doc_keys()
    assert code_keys() - documented == set()
    for key in documented:
        assert any(as_expr(key).intersects(as_expr(c)) for c in code_keys()), key
    commands = {k.rsplit("/", 1)[1] for k in documented if "/cmd/" in k} - {"*"}
    assert commands == set(COMMANDS) == set(models.COMMAND_PAYLOADS) == set(models.REPLIES)


def test_command_payloads_and_replies_match_the_models():
    table = rows("station/<id>/cmd/")
    assert set(table) == {K.command(c) for c in COMMANDS}
    for key, (_, payload, reply) in table.items():
        name = key.rsplit("/", 1)[1]
        assert names(payload) == set(models.COMMAND_PAYLOADS[name].model_fields), name
        model = models.REPLIES[name]
        assert set(model.model_fields) <= names(reply), name
        assert names(reply) <= all_fields(model), name
    method = values(table[K.command("calibrate")][1], "method")
    assert method == set(models.CalibrationMethod)


def test_publications_match_the_models():
    table = rows("station/<id>/")
    publications = {k: v for k, v in table.items() if "/cmd/" not in k}
    assert set(publications) == set(PUBLICATIONS)
    for key, (_, _, payload) in publications.items():
        fields = set().union(*(set(m.model_fields) for m in PUBLICATIONS[key]))
        nested = set().union(*(all_fields(m) for m in PUBLICATIONS[key]))
        assert fields <= names(payload) <= nested, key
    assert values(publications[K.state][2], "state") == set(models.State)


def test_the_result_payload_block_matches_the_models():
    block = DOC.split("## Result payload", 1)[1].split("```json", 1)[1].split("```", 1)[0]
    documented = set(re.findall(r'"(\w+)":', block))
    assert documented == all_fields(models.CycleResult) | {"schema"}


def test_command_parsing_names_the_field():
    with pytest.raises(ValueError, match=r"payload\.method: expected one of"):
        parse_command("calibrate", b'{"method": "magic", "robots": ["r1"]}')
    with pytest.raises(ValueError, match=r"named more than once: \['r1'\]"):
        parse_command("calibrate", b'{"method": "posture", "robots": ["r1", "r2", "r1"]}')
    with pytest.raises(ValueError, match="nests deeper than 32"):
        parse_command("measure", b"[" * 5000 + b"]" * 5000)
    with pytest.raises(ValueError, match=r"payload is not JSON: Exceeds the limit \(4300 digits\)"):
        parse_command("ack", b'{"run_id": "x", "seq": ' + b"9" * 5000 + b"}")
    assert parse_command("calibrate", b'{"method": "kinematic", "robots": ["r3"]}').method is (
        models.CalibrationMethod.KINEMATIC
    )
    with pytest.raises(ValueError, match=r"payload\.schema: expected 1"):
        parse_payload(models.StatePublication, {"state": "idle", "reason": "", "t": "x"})


def test_no_key_string_is_built_outside_station_api():
    # a key: `station/` then an id (a literal, a placeholder or a wildcard), or a command (the
    # HMI's HTTP routes `/api/cmd/<name>` are not keys)
    pattern = re.compile(r"""["']station/(\{|sim1\b|\*)|(?<!/api)/cmd/\{|["']cmd/""")
    offenders = []
    for top in ("station", "drivers", "sim_devices", "bench", "tests"):
        for path in (ROOT / top).rglob("*.py"):
            if path.parts[-2:] == ("api", "keys.py") or path == Path(__file__):
                continue
            for n, line in enumerate(path.read_text().splitlines(), 1):
                if pattern.search(line):
                    offenders.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert offenders == []
