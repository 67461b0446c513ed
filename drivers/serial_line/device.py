"""Shared base of the serial line devices (tracker, arm): transport, request client, reconnect.

A subclass gives its talker, its unsolicited verbs and a handshake; `_ask(verb, parse, *args)`
sends one request and turns an `ER` reply into DeviceReportedError and an unparsable reply into
ProtocolError. Public methods wrap `_ask` in `DeviceDriver._exchange` for timeout and counting.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

from drivers.base import DeviceDriver, LinkConfig
from drivers.errors import DeviceReportedError, Disconnected, ProtocolError
from drivers.serial_line.client import LineClient
from drivers.serial_line.transport import SerialLineTransport

T = TypeVar("T")


@dataclass(frozen=True)
class SerialPortConfig:
    """url: tty path or pyserial URL (`/dev/ttyUSB0`, a pty path, `socket://127.0.0.1:4001`);
    baudrate, bytesize, parity ("N", "E", "O"), stopbits, rtscts: UART settings (ignored by
    socket URLs); link: timeouts and reconnect backoff."""

    url: str
    baudrate: int = 115200
    bytesize: int = 8
    parity: str = "N"
    stopbits: float = 1
    rtscts: bool = False
    link: LinkConfig = field(default_factory=LinkConfig)

    def __post_init__(self) -> None:
        if not self.url:
            raise ValueError("url: empty; expected a device path or a pyserial URL")
        if self.baudrate <= 0:
            raise ValueError(f"baudrate: must be > 0, got {self.baudrate!r}")
        if self.bytesize not in (5, 6, 7, 8):
            raise ValueError(f"bytesize: expected 5..8, got {self.bytesize!r}")
        if self.parity not in ("N", "E", "O", "M", "S"):
            raise ValueError(f"parity: expected N, E, O, M or S, got {self.parity!r}")
        if self.stopbits not in (1, 1.5, 2):
            raise ValueError(f"stopbits: expected 1, 1.5 or 2, got {self.stopbits!r}")

    def serial_settings(self) -> dict[str, object]:
        """Keyword arguments for `serial.serial_for_url`."""
        return {
            "baudrate": self.baudrate,
            "bytesize": self.bytesize,
            "parity": self.parity,
            "stopbits": self.stopbits,
            "rtscts": self.rtscts,
        }


ErrorDecoder = Callable[[list[str]], tuple[str, str]]
"""Turns the fields of an `ER` reply into (code, message) for DeviceReportedError."""


class SerialLineDevice(DeviceDriver):
    """Serial line device on one port; subclasses implement `_handshake()`."""

    talker: str = ""
    unsolicited_verbs: frozenset[str] = frozenset()
    fail_on_corrupt: bool = True

    def __init__(self, name: str, port: SerialPortConfig, decode_error: ErrorDecoder) -> None:
        super().__init__(name, port.link)
        self.port = port
        self._decode_error = decode_error
        self._transport: SerialLineTransport | None = None
        self._client: LineClient | None = None
        self._lock = asyncio.Lock()

    # -- overridable ----------------------------------------------------------------------------
    async def _handshake(self) -> None:
        """Runs right after the port opened (inside the connect timeout)."""

    def _on_unsolicited(self, fields: list[str]) -> None:
        """Receives stream messages (verbs in `unsolicited_verbs`)."""

    # -- DeviceDriver ---------------------------------------------------------------------------
    async def _open(self) -> None:
        client = LineClient(
            self.name,
            self.talker,
            self._write,
            self._health,
            unsolicited_verbs=self.unsolicited_verbs,
            unsolicited=self._on_unsolicited,
            fail_on_corrupt=self.fail_on_corrupt,
        )
        transport = SerialLineTransport(
            self.port.url,
            self.port.serial_settings(),
            on_line=client.on_line,
            on_frame_error=client.on_frame_error,
            on_lost=self._link_lost,
        )
        self._client, self._transport = client, transport
        await transport.open()
        await self._handshake()

    async def _close(self) -> None:
        transport, self._transport = self._transport, None
        if self._client is not None:
            self._client.fail_all("closed")
        if transport is not None:
            await transport.close()

    def _on_lost(self, reason: str) -> None:
        if self._client is not None:
            self._client.fail_all(f"link lost: {reason}")

    async def _write(self, payload: str) -> None:
        transport = self._transport
        if transport is None:
            raise OSError("port closed")
        await transport.write_line(payload)

    # -- requests -------------------------------------------------------------------------------
    async def _ask(self, verb: str, parse: Callable[[list[str]], T], *args: str) -> T:
        client = self._client
        if client is None:
            raise Disconnected(self.name, f"{verb}: port not open")
        fields = await client.request(verb, *args)
        if fields[1] == "ER":
            try:
                code, message = self._decode_error(fields)
            except ValueError as exc:
                raise ProtocolError(self.name, f"{verb}: bad error reply: {exc}") from None
            raise DeviceReportedError(self.name, code, message)
        try:
            return parse(fields)
        except (ValueError, IndexError) as exc:
            raise ProtocolError(
                self.name, f"{verb}: bad reply {','.join(fields)!r}: {exc}"
            ) from None

    async def _request(
        self,
        what: str,
        verb: str,
        parse: Callable[[list[str]], T],
        *args: str,
        timeout_s: float | None,
    ) -> T:
        """One request through the template: serialised, timed out, counted."""
        async with self._lock:
            return await self._exchange(what, lambda: self._ask(verb, parse, *args), timeout_s)
