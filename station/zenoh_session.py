"""Opening Zenoh sessions the project's way: no multicast scouting, explicit endpoints.

Every session the project opens goes through `open_session`, which forces
`scouting/multicast/enabled = false` (the default scouts 224.0.0.224, which this project never
sends to) and sets the given endpoints. A JSON5 config file may supply the rest (auth, access
control, a router's listen endpoints); explicit arguments win over the file.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import zenoh

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


def session_config(
    mode: str = "client",
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    config_file: str | Path | None = None,
) -> zenoh.Config:
    """A Zenoh config with multicast scouting off and the given endpoints."""
    conf = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    return conf


def open_session(
    mode: str = "client",
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    config_file: str | Path | None = None,
) -> zenoh.Session:
    """Open a session (see `session_config`)."""
    return zenoh.open(session_config(mode, connect, listen, config_file))


def run_router(listen: Sequence[str] = (DEFAULT_ROUTER,)) -> zenoh.Session:
    """A Python session in router mode: routes between clients (no zenohd needed)."""
    return open_session("router", listen=listen)
