"""A socketcand server (raw mode only) on 127.0.0.1 for simulated CAN devices.

Serves the subset of the socketcand text protocol that python-can's `socketcand` client uses:
greeting `< hi >`, `< open <channel> >` -> `< ok >`, `< rawmode >` -> `< ok >` (each reply its own
write, nothing else before raw mode is acknowledged), then frames `< frame <id> <sec>.<usec>
<data> >` to the client and `< send <id> <dlc> <b0> ... >` from it. A frame sent by one client
reaches every other raw-mode client of the channel and the `on_frame` callback, as on a bus.
docs/protocols.md has the byte-level description.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass

CAN_ERR_BUSOFF = 0x040  # SocketCAN error class: the controller went bus-off

log = logging.getLogger(__name__)

MAX_MESSAGE_CHARS = 200
# python-can reads each handshake reply with one recv() and compares it exactly, so the first
# frame must not share a TCP segment with the raw-mode `< ok >`: wait this long after it.
RAWMODE_SETTLE_S = 0.05
# A client that lets this much output pile up is too slow; it is disconnected.
MAX_CLIENT_BACKLOG_BYTES = 1 << 20


class SocketcandSyntaxError(ValueError):
    """A client message is not valid socketcand syntax."""


@dataclass(frozen=True)
class Open:
    channel: str


@dataclass(frozen=True)
class RawMode:
    pass


@dataclass(frozen=True)
class Send:
    can_id: int
    extended: bool
    data: bytes


Command = Open | RawMode | Send


def format_id(can_id: int, extended: bool) -> str:
    """3 hex digits for an 11-bit id, 8 for a 29-bit id (the client tells them by length)."""
    if extended:
        if not 0 <= can_id <= 0x1FFFFFFF:
            raise ValueError(f"extended CAN id 0x{can_id:X} out of range")
        return f"{can_id:08X}"
    if not 0 <= can_id <= 0x7FF:
        raise ValueError(f"standard CAN id 0x{can_id:X} out of range")
    return f"{can_id:03X}"


def format_frame(can_id: int, data: bytes, timestamp_s: float, extended: bool = False) -> bytes:
    """`< frame <id> <sec>.<usec> <data> >`, data one contiguous hex token (%02X per byte)."""
    if len(data) > 8:
        raise ValueError(f"CAN frame data has {len(data)} bytes, at most 8")
    usec_total = round(timestamp_s * 1e6)
    sec, usec = divmod(usec_total, 1_000_000)
    text = f"< frame {format_id(can_id, extended)} {sec}.{usec:06d} {bytes(data).hex().upper()} >"
    return text.encode("ascii")


def format_error(error_id: int, timestamp_s: float) -> bytes:
    """`< error <id> <sec>.<usec> >`: an error frame as python-can's client parses it;
    `error_id` is the 29-bit error class (SocketCAN CAN_ERR_* bits, e.g. 0x004 controller)."""
    usec_total = round(timestamp_s * 1e6)
    sec, usec = divmod(usec_total, 1_000_000)
    return f"< error {format_id(error_id, True)} {sec}.{usec:06d} >".encode("ascii")


def parse_command(message: str) -> Command:
    """Parse one `< ... >` message from a client."""
    if not (message.startswith("<") and message.endswith(">")):
        raise SocketcandSyntaxError(f"not enclosed in < >: {message[:40]!r}")
    tokens = message[1:-1].split()
    if not tokens:
        raise SocketcandSyntaxError("empty message")
    verb, args = tokens[0], tokens[1:]
    if verb == "open":
        if len(args) != 1:
            raise SocketcandSyntaxError(f"open takes one channel name, got {len(args)} tokens")
        return Open(args[0])
    if verb == "rawmode":
        if args:
            raise SocketcandSyntaxError("rawmode takes no arguments")
        return RawMode()
    if verb == "send":
        return _parse_send(args)
    raise SocketcandSyntaxError(f"unknown command {verb[:20]!r}")


def _parse_send(args: list[str]) -> Send:
    if len(args) < 2:
        raise SocketcandSyntaxError("send needs an id and a dlc")
    id_text, dlc_text, byte_texts = args[0], args[1], args[2:]
    if len(id_text) not in (3, 8):
        raise SocketcandSyntaxError(f"send id {id_text[:12]!r} must have 3 or 8 hex digits")
    if any(len(b) > 2 for b in byte_texts):
        raise SocketcandSyntaxError("send: a data byte has more than 2 hex digits")
    try:
        can_id = int(id_text, 16)
        dlc = int(dlc_text, 16)
        data = bytes(int(b, 16) for b in byte_texts)
    except ValueError as exc:
        raise SocketcandSyntaxError(f"send: not hexadecimal: {exc}") from exc
    extended = len(id_text) == 8
    if can_id > (0x1FFFFFFF if extended else 0x7FF):
        raise SocketcandSyntaxError(f"send id 0x{can_id:X} out of range")
    if dlc > 8 or dlc != len(data):
        raise SocketcandSyntaxError(f"send dlc {dlc} does not match {len(data)} data bytes")
    return Send(can_id, extended, data)


class MessageSplitter:
    """Cuts a byte stream into `< ... >` messages; bytes outside messages are counted."""

    def __init__(self) -> None:
        self._buffer = ""
        self.garbage_chars = 0

    def feed(self, chunk: bytes) -> list[str]:
        self._buffer += chunk.decode("ascii", errors="replace")
        messages: list[str] = []
        while True:
            start = self._buffer.find("<")
            if start < 0:
                self.garbage_chars += len(self._buffer.strip())
                self._buffer = ""
                break
            self.garbage_chars += len(self._buffer[:start].strip())
            self._buffer = self._buffer[start:]
            end = self._buffer.find(">")
            if end < 0:
                if len(self._buffer) > MAX_MESSAGE_CHARS:
                    self.garbage_chars += len(self._buffer)
                    self._buffer = ""
                break
            messages.append(self._buffer[: end + 1])
            self._buffer = self._buffer[end + 1 :]
        return messages


FrameCallback = Callable[[str, int, bytes, bool], None]


@dataclass(eq=False)
class _Client:
    writer: asyncio.StreamWriter
    channel: str | None = None
    raw: bool = False


class SocketcandServer:
    """socketcand raw-mode server for `channels` on `host`:`port` (port 0: a free one).

    `publish()` puts a frame on a channel (every raw-mode client receives it); `on_frame` is
    called with (channel, can_id, data, extended) for each frame a client sends.
    """

    def __init__(
        self,
        channels: tuple[str, ...] = ("can0",),
        host: str = "127.0.0.1",
        port: int = 0,
        on_frame: FrameCallback | None = None,
    ) -> None:
        self.channels = channels
        self.host = host
        self._port = port
        self.on_frame = on_frame
        self._server: asyncio.Server | None = None
        self._clients: set[_Client] = set()
        self._tasks: set[asyncio.Task[None]] = set()
        self.syntax_errors = 0
        self.garbage_chars = 0
        self.dropped_slow_clients = 0
        self.frames_published = 0

    @property
    def port(self) -> int:
        if self._server is None:
            raise RuntimeError("socketcand server not started")
        return int(self._server.sockets[0].getsockname()[1])

    @property
    def raw_clients(self) -> int:
        return sum(1 for c in self._clients if c.raw)

    async def start(self) -> None:
        self._server = await asyncio.start_server(self._serve_client, self.host, self._port)
        self._port = self.port
        log.info("socketcand server on %s:%d channels %s", self.host, self._port, self.channels)

    async def stop(self) -> None:
        if self._server is not None:
            self._server.close()
        self.drop_clients()
        # Closed writers end each client task at its next read; cancel only stragglers.
        if self._tasks:
            _done, pending = await asyncio.wait(set(self._tasks), timeout=1.0)
            for task in pending:
                task.cancel()
        if self._server is not None:
            await self._server.wait_closed()
            self._server = None

    def drop_clients(self) -> None:
        """Fault injection: close every client connection (the listener stays open)."""
        for client in list(self._clients):
            client.writer.close()
        self._clients.clear()

    def publish(
        self,
        channel: str,
        can_id: int,
        data: bytes,
        timestamp_s: float | None = None,
        extended: bool = False,
    ) -> None:
        """Send one frame to every raw-mode client of `channel` (epoch timestamp, now if None)."""
        stamp = time.time() if timestamp_s is None else timestamp_s
        self._broadcast(channel, format_frame(can_id, data, stamp, extended), exclude=None)
        self.frames_published += 1

    def publish_error(self, channel: str, error_id: int, timestamp_s: float | None = None) -> None:
        """Fault injection: an error frame (`< error ... >`) to every raw-mode client."""
        stamp = time.time() if timestamp_s is None else timestamp_s
        self._broadcast(channel, format_error(error_id, stamp), exclude=None)

    def _broadcast(self, channel: str, payload: bytes, exclude: _Client | None) -> None:
        for client in list(self._clients):
            if client is exclude or not client.raw or client.channel != channel:
                continue
            if client.writer.transport.get_write_buffer_size() > MAX_CLIENT_BACKLOG_BYTES:
                self.dropped_slow_clients += 1
                client.writer.close()
                self._clients.discard(client)
                continue
            client.writer.write(payload)

    async def _serve_client(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter
    ) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._tasks.add(task)
        sock = writer.get_extra_info("socket")
        if sock is not None:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        client = _Client(writer)
        self._clients.add(client)
        splitter = MessageSplitter()
        try:
            writer.write(b"< hi >")
            await writer.drain()
            while chunk := await reader.read(4096):
                for message in splitter.feed(chunk):
                    await self._handle(client, message)
        except (ConnectionError, OSError):
            pass
        finally:
            self.garbage_chars += splitter.garbage_chars
            self._clients.discard(client)
            writer.close()
            self._tasks.discard(task)

    async def _handle(self, client: _Client, message: str) -> None:
        try:
            command = parse_command(message)
        except SocketcandSyntaxError as exc:
            self.syntax_errors += 1
            log.warning("socketcand: bad message %r: %s", message[:60], exc)
            if not client.raw:
                await self._reply(client, b"< error syntax >")
            return
        if isinstance(command, Open):
            if client.channel is not None or command.channel not in self.channels:
                await self._reply(client, b"< error could not open bus >")
                return
            client.channel = command.channel
            await self._reply(client, b"< ok >")
        elif isinstance(command, RawMode):
            if client.channel is None:
                await self._reply(client, b"< error no bus open >")
                return
            await self._reply(client, b"< ok >")
            await asyncio.sleep(RAWMODE_SETTLE_S)
            client.raw = True
        elif client.raw and client.channel is not None:
            frame = format_frame(command.can_id, command.data, time.time(), command.extended)
            self._broadcast(client.channel, frame, exclude=client)
            if self.on_frame is not None:
                self.on_frame(client.channel, command.can_id, command.data, command.extended)
        else:
            await self._reply(client, b"< error not in raw mode >")

    @staticmethod
    async def _reply(client: _Client, text: bytes) -> None:
        client.writer.write(text)
        await client.writer.drain()
