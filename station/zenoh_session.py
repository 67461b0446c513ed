"""Opening Zenoh sessions the project's way: no multicast scouting, explicit endpoints, and the
user/password of a principal taken from a file or the environment (docs/security.md).

Every session the project opens goes through `open_session`, which forces
`scouting/multicast/enabled = false` (the default scouts 224.0.0.224, which this project never
sends to) and sets the given endpoints. A JSON5 config file may supply the rest (TLS, a router's
listen endpoints, access control); explicit arguments win over the file.

Credentials of a client session, first found wins: the `credentials_file` argument, the file
named by `STATION_ZENOH_CREDENTIALS`, or `STATION_ZENOH_USER` with `STATION_ZENOH_PASSWORD`.
A credentials file is JSON `{"user": "...", "password": "..."}` readable by its owner only
(`python -m station.tools.credentials` writes them). Secrets never come from a command line.
"""

from __future__ import annotations

import json
import os
import re
import stat
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import zenoh

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
CREDENTIALS_ENV = "STATION_ZENOH_CREDENTIALS"
USER_ENV = "STATION_ZENOH_USER"
PASSWORD_ENV = "STATION_ZENOH_PASSWORD"
SAFE_USER = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


class CredentialsError(ValueError):
    """A credentials file or variable is missing, unreadable, too open or malformed."""


@dataclass(frozen=True)
class Credentials:
    """A Zenoh user/password principal (`transport/auth/usrpwd`)."""

    user: str
    password: str

    def __repr__(self) -> str:  # never print the secret
        return f"Credentials(user={self.user!r}, password=<hidden>)"


def load_credentials(path: str | Path) -> Credentials:
    """The principal in a credentials file; refused if group or others may read it."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CredentialsError(f"credentials file {path}: {exc.strerror or exc}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise CredentialsError(
            f"credentials file {path}: mode {stat.S_IMODE(mode):04o} lets others read it; "
            "chmod 600 it (or 400)"
        )
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise CredentialsError(f"credentials file {path}: not JSON ({exc})") from None
    if not isinstance(data, dict) or set(data) != {"user", "password"}:
        keys = sorted(data) if isinstance(data, dict) else type(data).__name__
        raise CredentialsError(
            f'credentials file {path}: expected {{"user": ..., "password": ...}}, got {keys}'
        )
    return _checked(data["user"], data["password"], str(path))


def _checked(user: object, password: object, where: str) -> Credentials:
    if not isinstance(user, str) or not SAFE_USER.match(user):
        raise CredentialsError(f"{where}: user must be 1-64 letters, digits, '_' or '-'")
    if (
        not isinstance(password, str)
        or not password
        or ":" in password
        or password.strip() != password
    ):
        raise CredentialsError(
            f"{where}: password must be a non-empty string without ':' or surrounding blanks"
        )
    return Credentials(user, password)


def find_credentials(
    credentials_file: str | Path | None = None, env: Mapping[str, str] | None = None
) -> Credentials | None:
    """The credentials of this process (see the module docstring), or None if none are set."""
    env = os.environ if env is None else env
    if credentials_file:
        return load_credentials(credentials_file)
    if env.get(CREDENTIALS_ENV):
        return load_credentials(env[CREDENTIALS_ENV])
    user, password = env.get(USER_ENV), env.get(PASSWORD_ENV)
    if user is None and password is None:
        return None
    if not (user and password):
        raise CredentialsError(f"set both {USER_ENV} and {PASSWORD_ENV}, or neither")
    return _checked(user, password, f"{USER_ENV}/{PASSWORD_ENV}")


def session_config(
    mode: str = "client",
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    config_file: str | Path | None = None,
    credentials: Credentials | None = None,
) -> zenoh.Config:
    """A Zenoh config with multicast scouting off, the given endpoints and credentials."""
    conf = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if credentials is not None:
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(credentials.user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(credentials.password))
    return conf


def open_session(
    mode: str = "client",
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    config_file: str | Path | None = None,
    credentials_file: str | Path | None = None,
) -> zenoh.Session:
    """Open a session (see `session_config`); a client or peer authenticates with
    `find_credentials(credentials_file)` when any are set."""
    creds = find_credentials(credentials_file) if mode != "router" else None
    return zenoh.open(session_config(mode, connect, listen, config_file, creds))


def router_config(
    listen: Sequence[str] = (),
    config_file: str | Path | None = None,
    dictionary_file: str | Path | None = None,
) -> zenoh.Config:
    """A router's config: `config_file` (e.g. config/zenoh/router.json5) with, if given, its
    listen endpoints and the path of its user/password dictionary replaced. Neither a file nor
    endpoints: the unauthenticated loopback router on `DEFAULT_ROUTER`."""
    if not listen and config_file is None:
        listen = (DEFAULT_ROUTER,)
    conf = session_config("router", listen=listen, config_file=config_file)
    if dictionary_file is not None:
        conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(dictionary_file)))
    return conf


def run_router(
    listen: Sequence[str] = (),
    config_file: str | Path | None = None,
    dictionary_file: str | Path | None = None,
) -> zenoh.Session:
    """A Python session in router mode: routes between clients (no zenohd needed). Without a
    config file it is the unauthenticated loopback router of the demo and the tests."""
    return zenoh.open(router_config(listen, config_file, dictionary_file))


def selector_parameters(query: zenoh.Query) -> dict[str, str]:
    """A query's selector parameters (`key?a=1;b=x`) as a dict (zenoh's stub types the
    iteration of `Parameters` wrongly, hence the cast)."""
    return dict(cast(Iterable[tuple[str, str]], query.parameters))
