"""Serve a simulated serial line device on a pty pair or on TCP (a serial device server).

pty: the sim owns the master fd (read through `loop.add_reader`, written with buffering) and
keeps its own slave fd open so the pty survives the driver closing it; the driver opens `url`,
the slave path, or a stable symlink to it (`link_path`, like a udev `/dev/serial/by-id` name), so
a restarted sim on a new pty is found again under the same name. tcp: the driver opens
`socket://127.0.0.1:<port>`; one client at a time, a new client replaces the old one.

This module frames lines on its own, from the documented format, and does not import the
driver's codec: the sim is a second implementation of the protocol, so a codec bug cannot hide
by being shared. Framing: `$<payload>*<XOR hex>\\r\\n` (docs/protocols.md).
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import logging
import os
import tty
from typing import Literal, Protocol

log = logging.getLogger(__name__)

MAX_WRITE_BUFFER = 64 * 1024
"""Bytes the pty side keeps for a driver that does not read; more are dropped like a full UART."""


def frame(payload: str, corrupt: bool = False) -> bytes:
    """`$payload*hh\\r\\n`; corrupt=True sends a wrong checksum (fault injection)."""
    raw = payload.encode("ascii")
    xor = 0
    for byte in raw:
        xor ^= byte
    if corrupt:
        xor ^= 0x5A
    return b"$%s*%02X\r\n" % (raw, xor)


class _Splitter:
    """Cuts the incoming byte stream at LF; yields good payloads, counts bad frames."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.bad_frames = 0

    def feed(self, data: bytes) -> list[str]:
        self._buf += data
        lines = []
        while (end := self._buf.find(b"\n")) >= 0:
            raw = bytes(self._buf[: end + 1])
            del self._buf[: end + 1]
            payload = self._check(raw)
            if payload is None:
                self.bad_frames += 1
            else:
                lines.append(payload)
        if len(self._buf) > 1024:  # no line end for far too long: drop
            self._buf.clear()
            self.bad_frames += 1
        return lines

    @staticmethod
    def _check(raw: bytes) -> str | None:
        start = raw.rfind(b"$")
        if start < 0 or not raw.endswith(b"\r\n") or len(raw) - start < 6:
            return None
        body, star, hh = raw[start + 1 : -5], raw[-5:-4], raw[-4:-2]
        if star != b"*":
            return None
        xor = 0
        for byte in body:
            xor ^= byte
        try:
            ok = int(hh, 16) == xor and hh.upper() == hh
            return body.decode("ascii") if ok else None
        except ValueError:
            return None


class LineDevice(Protocol):
    """What a simulated device gives the port: handlers for lines, attach/detach."""

    def attach(self, port: SimSerialPort) -> None: ...

    def detach(self) -> None: ...

    def on_line(self, payload: str) -> None: ...


class SimSerialPort:
    """One simulated serial port. `url` is what the driver opens; start()/stop() may repeat."""

    def __init__(
        self,
        device: LineDevice,
        mode: Literal["pty", "tcp"] = "pty",
        host: str = "127.0.0.1",
        port: int = 0,
        link_path: str | None = None,
    ) -> None:
        if mode not in ("pty", "tcp"):
            raise ValueError(f"mode: expected 'pty' or 'tcp', got {mode!r}")
        if host != "127.0.0.1" and mode == "tcp":
            log.warning("sim serial port serving on %s (not loopback)", host)
        self.device = device
        self.mode = mode
        self.host = host
        self.port = port
        self.link_path = link_path
        self.url = ""
        self.dropped_bytes = 0
        self._splitter = _Splitter()
        self._master: int | None = None
        self._slave: int | None = None
        self._out = bytearray()
        self._server: asyncio.Server | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._client_tasks: set[asyncio.Task[None]] = set()

    @property
    def bad_frames(self) -> int:
        """Frames from the driver that failed the sim's checks (checksum, framing)."""
        return self._splitter.bad_frames

    @property
    def running(self) -> bool:
        return self._master is not None or self._server is not None

    async def start(self) -> None:
        if self.running:
            return
        if self.mode == "pty":
            self._start_pty()
        else:
            await self._start_tcp()
        self.device.attach(self)
        log.info("sim serial port %s serving %s", self.url, type(self.device).__name__)

    async def stop(self) -> None:
        """Unplug: the driver sees its port fail (EIO on a pty, EOF on TCP)."""
        if not self.running:
            return
        self.device.detach()
        if self.mode == "pty":
            self._stop_pty()
        else:
            await self._stop_tcp()

    # -- output (called by the device) ---------------------------------------------------------
    def send_line(self, payload: str, corrupt: bool = False) -> None:
        self.send_raw(frame(payload, corrupt))

    def send_raw(self, data: bytes) -> None:
        if self.mode == "tcp":
            if self._writer is not None and not self._writer.is_closing():
                self._writer.write(data)
            else:
                self.dropped_bytes += len(data)
            return
        if self._master is None:
            self.dropped_bytes += len(data)
            return
        room = MAX_WRITE_BUFFER - len(self._out)
        self.dropped_bytes += max(0, len(data) - room)
        self._out += data[: max(0, room)]
        self._flush()

    # -- pty -----------------------------------------------------------------------------------
    def _start_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        path = os.ttyname(slave)
        if self.link_path:
            tmp = f"{self.link_path}.tmp{os.getpid()}"
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            os.symlink(path, tmp)
            os.replace(tmp, self.link_path)
            path = self.link_path
        self.url = path
        self._out.clear()
        asyncio.get_running_loop().add_reader(master, self._on_readable)

    def _stop_pty(self) -> None:
        loop = asyncio.get_running_loop()
        master, slave = self._master, self._slave
        self._master = self._slave = None
        if master is not None:
            loop.remove_reader(master)
            loop.remove_writer(master)
            os.close(master)
        if slave is not None:
            os.close(slave)
        if self.link_path:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.link_path)
        self._out.clear()

    def _on_readable(self) -> None:
        if self._master is None:
            return
        try:
            data = os.read(self._master, 4096)
        except BlockingIOError:
            return
        except OSError as exc:
            if exc.errno != errno.EIO:
                raise
            return
        self._receive(data)

    def _flush(self) -> None:
        master = self._master
        if master is None or not self._out:
            return
        try:
            written = os.write(master, self._out)
        except BlockingIOError:
            written = 0
        del self._out[:written]
        loop = asyncio.get_running_loop()
        if self._out:
            loop.add_writer(master, self._flush)
        else:
            loop.remove_writer(master)

    # -- tcp -----------------------------------------------------------------------------------
    async def _start_tcp(self) -> None:
        self._server = await asyncio.start_server(
            self._on_client, self.host, self.port, reuse_address=True
        )
        self.port = self._server.sockets[0].getsockname()[1]  # a restart keeps the port
        self.url = f"socket://{self.host}:{self.port}"

    async def _stop_tcp(self) -> None:
        server, self._server = self._server, None
        if server is not None:
            server.close()
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.close()  # the client task then reads EOF and ends
        if self._client_tasks:
            _, late = await asyncio.wait(set(self._client_tasks), timeout=1.0)
            for task in late:
                task.cancel()
        if server is not None:
            await server.wait_closed()

    async def _on_client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._client_tasks.add(task)
        if self._writer is not None:
            self._writer.close()
        self._writer = writer
        try:
            while data := await reader.read(4096):
                self._receive(data)
        except (ConnectionError, OSError):
            pass
        finally:
            self._client_tasks.discard(task)
            if self._writer is writer:
                self._writer = None
            writer.close()

    def _receive(self, data: bytes) -> None:
        for payload in self._splitter.feed(data):
            self.device.on_line(payload)
