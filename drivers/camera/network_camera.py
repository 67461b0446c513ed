"""Network camera backend: captures over TCP with the documented frame protocol.

This is what the daemon runs against the simulated camera (and any camera server speaking the
protocol of docs/protocols.md). Every response is read in full and handed to the request with the
same request_id, so a response that arrives after its request timed out is dropped as stale and
never read as the answer to the next capture. The socket is read straight into each response's
own buffer (`asyncio.BufferedProtocol`): an image is received without the copies, the buffer
growth and the pause/resume rounds of a stream reader, and becomes the frame's array as it is.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable, Generator
from dataclasses import dataclass, field

import numpy as np

from drivers.base import DeviceDriver, LinkConfig
from drivers.camera import netcam_protocol as proto
from drivers.camera.interface import Frame, Lights
from drivers.errors import DeviceReportedError, Disconnected, ProtocolError, StaleData


@dataclass(frozen=True)
class NetworkCameraConfig:
    """host/port of the camera server; exposure_us: requested with every capture (None: the
    camera's own); max_payload_bytes bounds one frame."""

    host: str
    port: int
    name: str = "camera"
    link: LinkConfig = field(default_factory=lambda: LinkConfig(timeout_s=2.0))
    exposure_us: int | None = None
    max_payload_bytes: int = 64 * 1024 * 1024

    def __post_init__(self) -> None:
        if not 0 < self.port < 65536:
            raise ValueError(f"port: expected 1..65535, got {self.port!r}")
        if self.exposure_us is not None and not 0 < self.exposure_us < 2**32:
            raise ValueError(f"exposure_us: expected 1..2^32-1 or None, got {self.exposure_us!r}")


Response = tuple[proto.ResponseHeader, bytearray]
Parser = Generator[int, bytearray, None]
"""Yields how many bytes it needs next and is sent a buffer of exactly that many; returns when
the stream cannot be framed any further."""


class _ResponseReader(asyncio.BufferedProtocol):
    """Receives the stream into buffers of the sizes `parser` asks for, one after the other,
    and sends each full one to it; `on_lost(reason)` when the connection ends (not after
    `close()`)."""

    def __init__(self, parser: Parser, on_lost: Callable[[str], None]) -> None:
        self._parser = parser
        self._on_lost = on_lost
        self.transport: asyncio.Transport | None = None
        self.closing = False
        self._next(next(parser))

    def _next(self, n: int) -> None:
        self._buffer = bytearray(n)
        self._view = memoryview(self._buffer)
        self._filled = 0

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]  # a TCP connection's

    def get_buffer(self, sizehint: int) -> memoryview:
        return self._view[self._filled :]

    def buffer_updated(self, nbytes: int) -> None:
        self._filled += nbytes
        while self._filled == len(self._buffer):
            try:
                n = self._parser.send(self._buffer)
            except StopIteration:  # out of sync: the parser reported it
                self.close()
                return
            self._next(n)

    def close(self) -> None:
        self.closing = True
        if self.transport is not None:
            self.transport.close()

    def connection_lost(self, exc: Exception | None) -> None:
        if not self.closing:
            self.closing = True
            self._on_lost(f"read: {exc!r}" if exc else "read: connection closed by the camera")


class NetworkCamera(DeviceDriver):
    """`Camera` over the network camera protocol."""

    def __init__(self, config: NetworkCameraConfig) -> None:
        super().__init__(config.name, config.link)
        self.config = config
        self._protocol: _ResponseReader | None = None
        self._pending: dict[int, asyncio.Future[Response]] = {}
        self._request_id = 0
        self._last_sequence: int | None = None
        self._lock = asyncio.Lock()

    async def _open(self) -> None:
        self._last_sequence = None
        loop = asyncio.get_running_loop()
        _, self._protocol = await loop.create_connection(
            lambda: _ResponseReader(self._responses(), self._link_lost),
            self.config.host,
            self.config.port,
        )

    async def _close(self) -> None:
        protocol, self._protocol = self._protocol, None
        self._fail_pending("closed")
        if protocol is not None:
            protocol.close()

    def _on_lost(self, reason: str) -> None:
        self._fail_pending(f"link lost: {reason}")

    def _fail_pending(self, reason: str) -> None:
        for future in self._pending.values():
            if not future.done():
                future.set_exception(Disconnected(self.name, reason))

    def _responses(self) -> Parser:
        """Frames the response stream (see `Parser`); a header that cannot be framed drops
        the link, since the stream cannot be re-framed."""
        while True:
            raw = yield proto.RESPONSE.size
            try:
                header = proto.decode_response_header(raw)
            except ValueError as exc:
                self._health.error("framing_errors", f"response header: {exc}")
                self._link_lost(f"out of sync: {exc}")
                return
            if header.payload_len > self.config.max_payload_bytes:
                self._health.error("framing_errors", f"payload_len {header.payload_len}")
                self._link_lost(f"payload_len {header.payload_len} over the limit")
                return
            if header.version == proto.VERSION_LIGHTS:
                tail = yield proto.RESPONSE_V2_TAIL.size
                try:
                    header = proto.decode_response_tail(header, tail)
                except ValueError as exc:
                    self._health.error("framing_errors", f"response tail: {exc}")
                    self._link_lost(f"out of sync: {exc}")
                    return
            payload = yield header.payload_len
            future = self._pending.get(header.request_id)
            if future is None or future.done():
                self._health.error("stale_data", f"response to no request {header.request_id}")
                continue
            future.set_result((header, payload))

    async def capture(
        self,
        timeout_s: float | None = None,
        exposure_us: float | None = None,
        lights: Lights | None = None,
    ) -> Frame:
        """One frame; DeviceReportedError(code CAMERA_FAULT or BAD_REQUEST) if the camera fails.

        `exposure_us` is requested for this frame (None: the configured one, else the camera's).
        `lights` sends a version 2 request with those lights (None: a version 1 request, the
        camera's lights as they are); a frame whose reported lights differ from the requested
        ones raises ProtocolError.
        """
        exposure = round(exposure_us) if exposure_us else (self.config.exposure_us or 0)
        bits = None if lights is None else _light_bits(lights)
        async with self._lock:
            return await self._exchange(
                "capture", lambda: self._capture_once(exposure, bits), timeout_s
            )

    async def _capture_once(self, exposure_us: int, lights: int | None) -> Frame:
        protocol = self._protocol
        if protocol is None or protocol.transport is None or protocol.closing:
            raise Disconnected(self.name, "capture: not connected")
        self._request_id = self._request_id % 0xFFFFFFFF + 1
        request_id = self._request_id
        future: asyncio.Future[Response] = asyncio.get_running_loop().create_future()
        self._pending[request_id] = future
        try:
            try:
                request = proto.encode_request(request_id, exposure_us, lights=lights)
                protocol.transport.write(request)
            except (ConnectionError, OSError) as exc:
                raise Disconnected(self.name, f"write: {exc!r}") from exc
            header, payload = await future
        finally:
            self._pending.pop(request_id, None)
            if future.done() and not future.cancelled():
                future.exception()  # failed while the write failed: already reported
        return self._frame(header, payload, lights)

    def _frame(
        self, header: proto.ResponseHeader, payload: bytearray, lights: int | None = None
    ) -> Frame:
        if header.status != proto.Status.OK:
            try:
                code = proto.Status(header.status).name
            except ValueError:
                code = f"STATUS_{header.status}"
            raise DeviceReportedError(self.name, code, payload.decode("utf-8", "replace"))
        if not proto.crc_ok(header, payload):
            self._health.error("checksum_errors", f"frame {header.sequence}: CRC32 mismatch")
            raise ProtocolError(self.name, f"frame {header.sequence}: payload CRC32 mismatch")
        if lights is not None and header.lights != lights:
            raise ProtocolError(
                self.name,
                f"frame {header.sequence}: lights {header.lights:#x} (version {header.version}),"
                f" requested {lights:#x}",
            )
        last = self._last_sequence
        if last is not None and header.sequence <= last:
            raise StaleData(self.name, f"frame sequence {header.sequence} not after {last}")
        self._last_sequence = header.sequence
        # the payload buffer is the frame's own (writable, nobody else holds it): no copy
        image = np.frombuffer(payload, dtype=np.uint8).reshape(header.height, header.width)
        return Frame(
            image=image,
            timestamp_s=time.time(),
            exposure_us=float(header.exposure_us),
            sequence=header.sequence,
            device_time_s=header.timestamp_ns / 1e9,
            lights=Lights(
                laser=bool(header.lights & proto.LightBits.LASER),
                ring=bool(header.lights & proto.LightBits.RING),
            ),
        )


def _light_bits(lights: Lights) -> int:
    """The protocol's `lights` field for these lights."""
    return (proto.LightBits.LASER if lights.laser else 0) | (
        proto.LightBits.RING if lights.ring else 0
    )
