"""Where the joint reader's frames come from: a socketcand TCP stream read in bulk, or a
python-can bus. Both are read on the reader's receive thread with the same two calls:
`wait(timeout_s)` blocks until frames are there, `drain()` returns everything received so far
without blocking (so a thread that sleeps between drains gets the frames of that time in one
batch, from the kernel's socket buffer or the bus's queue).

socketcand is not read through python-can's client: it parses and wraps every frame in a
`can.Message` on its own (tens of microseconds per frame at the station's 6000 frames/s),
retries a refused connect in a busy loop for 10 s and takes a closed connection for silence.
Here the handshake runs on the event loop with the caller's timeout, the stream is read in
64 KiB chunks and parsed by `drivers.can_joints.socketcand`, and an EOF is a lost link.
"""

from __future__ import annotations

import asyncio
import contextlib
import select
import socket
from typing import Protocol

import can

from drivers.can_joints.codec import ERROR_FLAG, EXTENDED_FLAG, RawFrame
from drivers.can_joints.socketcand import MAX_MESSAGE_BYTES, SocketcandParser

READ_CHUNK_BYTES = 1 << 16
SOCKETCAND_GREETING = b"< hi >"
SOCKETCAND_OK = b"< ok >"


class FrameSource(Protocol):
    def wait(self, timeout_s: float) -> bool:
        """Block until frames can be drained (True) or `timeout_s` passed (False)."""
        ...

    def drain(self) -> tuple[list[RawFrame], list[str]]:
        """(frames received so far, texts of unparsable input); raises OSError or
        can.CanError when the link is gone."""
        ...

    def interrupt(self) -> None:
        """From another thread: make a blocked `wait` return soon."""
        ...

    def close(self) -> None: ...


class SocketcandHandshakeError(Exception):
    """The socketcand server's handshake went wrong; `greeting` when it did not greet."""

    def __init__(self, message: str, greeting: bool) -> None:
        super().__init__(message)
        self.greeting = greeting


class SocketcandSource:
    """A socketcand raw-mode connection (open it with `open_socketcand`)."""

    def __init__(self, sock: socket.socket, received: bytes) -> None:
        self._sock = sock
        self._parser = SocketcandParser()
        self._received = received  # bytes that came with the handshake's last reply

    def wait(self, timeout_s: float) -> bool:
        if self._received:
            return True
        readable, _, _ = select.select([self._sock], [], [], timeout_s)
        return bool(readable)

    def drain(self) -> tuple[list[RawFrame], list[str]]:
        frames, problems = self._parser.feed(self._received)
        self._received = b""
        while True:
            try:
                chunk = self._sock.recv(READ_CHUNK_BYTES)
            except BlockingIOError:
                break
            if not chunk:
                raise ConnectionError("socketcand server closed the connection")
            more, bad = self._parser.feed(chunk)
            frames += more
            problems += bad
            if len(chunk) < READ_CHUNK_BYTES:  # a short read emptied the socket buffer
                break
        return frames, problems

    def interrupt(self) -> None:
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_RDWR)

    def close(self) -> None:
        self._sock.close()


async def open_socketcand(host: str, port: int, channel: str) -> SocketcandSource:
    """Connect, expect `< hi >`, `< open channel >` -> `< ok >`, `< rawmode >` -> `< ok >`.
    Raises OSError (connect), SocketcandHandshakeError; the caller bounds the time."""
    loop = asyncio.get_running_loop()
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setblocking(False)
    try:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        await loop.sock_connect(sock, (host, port))
        buffer = b""

        async def reply() -> bytes:
            nonlocal buffer
            while b">" not in buffer:
                chunk = await loop.sock_recv(sock, 256)
                if not chunk:
                    raise ConnectionError("socketcand server closed the connection (handshake)")
                buffer += chunk
                if len(buffer) > MAX_MESSAGE_BYTES:
                    raise SocketcandHandshakeError(f"socketcand sent {buffer[:40]!r}...", False)
            end = buffer.index(b">") + 1
            message, buffer = buffer[:end].strip(), buffer[end:]
            return message

        greeting = await reply()
        if greeting != SOCKETCAND_GREETING:
            raise SocketcandHandshakeError(f"socketcand {host}:{port} greeted {greeting!r}", True)
        for command in (f"< open {channel} >".encode(), b"< rawmode >"):
            await loop.sock_sendall(sock, command)
            answer = await reply()
            if answer != SOCKETCAND_OK:
                raise SocketcandHandshakeError(
                    f"socketcand {host}:{port} answered {command.decode()} with {answer!r}", False
                )
        return SocketcandSource(sock, buffer)
    except BaseException:
        sock.close()
        raise


class PythonCanSource:
    """Any python-can bus (socketcan, pcan, kvaser, virtual): python-can's receive path costs
    per frame, the batching here only spares the wake-ups.

    A message python-can cannot parse makes its `recv` raise ValueError or IndexError (as its
    socketcand client does on a malformed frame; UnicodeDecodeError is a ValueError): that
    message is dropped and reported as a problem (the reader counts a framing error), the
    link stays. Only OSError and can.CanError mean the bus is gone.
    """

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self._first: can.Message | None = None
        self._problems: list[str] = []

    def _recv(self, timeout_s: float) -> can.Message | None:
        try:
            return self.bus.recv(timeout_s)
        except (ValueError, IndexError) as exc:
            self._problems.append(f"python-can: malformed message dropped: {exc!r}"[:200])
            return None

    def wait(self, timeout_s: float) -> bool:
        if self._first is None and not self._problems:
            self._first = self._recv(timeout_s)
        return self._first is not None or bool(self._problems)

    def drain(self) -> tuple[list[RawFrame], list[str]]:
        frames: list[RawFrame] = []
        msg = self._first if self._first is not None else self._recv(0.0)
        self._first = None
        while msg is not None:
            frames.append(raw_frame(msg))
            msg = self._recv(0.0)
        problems, self._problems = self._problems, []
        return frames, problems

    def interrupt(self) -> None:
        """Nothing to do: `wait` returns within its timeout."""

    def close(self) -> None:
        with contextlib.suppress(can.CanError, OSError):
            self.bus.shutdown()


def raw_frame(msg: can.Message) -> RawFrame:
    """A python-can message as a RawFrame (SocketCAN flag bits in the id)."""
    can_id = msg.arbitration_id
    if msg.is_extended_id:
        can_id |= EXTENDED_FLAG
    if msg.is_error_frame:
        can_id |= ERROR_FLAG
    return (can_id, bytes(msg.data), float(msg.timestamp))
