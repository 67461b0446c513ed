"""Writing the small, flat TOML files this project generates (tomllib only reads)."""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping


def toml_value(value: object) -> str:
    """TOML text of a str, bool, int, float or a (nested) list/tuple of them."""
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # a JSON string is a TOML basic string
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)  # shortest text that round-trips the float exactly
    if isinstance(value, tuple | list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {type(value).__name__}")


def toml_pairs(table: Mapping[str, object]) -> list[str]:
    """`key = value` lines of a table, skipping None values."""
    return [f"{k} = {toml_value(v)}" for k, v in table.items() if v is not None]


def toml_document(
    header: str,
    top: Mapping[str, object],
    arrays: Iterable[tuple[str, Iterable[Mapping[str, object]]]] = (),
) -> str:
    """A TOML document: comment header, top-level pairs, then arrays of tables `[[name]]`."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    lines += toml_pairs(top)
    for name, tables in arrays:
        for table in tables:
            lines += ["", f"[[{name}]]", *toml_pairs(table)]
    return "\n".join(lines) + "\n"
