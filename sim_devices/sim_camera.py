"""Simulated camera: a TCP server on 127.0.0.1 speaking the network camera protocol.

Each capture request is answered with an image from the injected `render()` (run in a worker
thread: a renderer may take a while). Header and payload are packed here from docs/protocols.md,
not with the driver's codec. A version 2 request carries the lights (laser lines, ring light) for
the frame: they are passed to `render(exposure_us, lights=SimLights(...))` when the renderer takes
a `lights` keyword; a renderer without it renders both lights on, so a version 2 request for
anything else is answered CAMERA_FAULT (the camera cannot switch them) rather than a wrong image.
Faults: `fail` (status CAMERA_FAULT), `silent` (no answer), `corrupt_crc`, `drop_connection`
(close the connection on the next request), `bad_header` ("magic": frames start with `SCFX`,
"version": version 9, "length": payload_len one more than width x height; "" is off).
"""

from __future__ import annotations

import asyncio
import contextlib
import inspect
import logging
import struct
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)

_REQUEST = struct.Struct(">4sHHII")  # magic, version, command, request_id, exposure_us
_LIGHTS = struct.Struct(">HH")  # version 2: lights (bit 0 laser, bit 1 ring), reserved
_RESPONSE = struct.Struct(">4sHHIIQIIIHHII")
STATUS_OK, STATUS_CAMERA_FAULT, STATUS_BAD_REQUEST = 0, 1, 2
LASER_BIT, RING_BIT = 1, 2
BOTH_LIGHTS = LASER_BIT | RING_BIT


@dataclass(frozen=True)
class SimLights:
    """Lights of one simulated capture: laser lines, ring light."""

    laser: bool = True
    ring: bool = True


def takes_lights(render: Callable[..., np.ndarray]) -> bool:
    """Does the callable accept a `lights` keyword (or any keyword)?"""
    try:
        params = inspect.signature(render).parameters.values()
    except (TypeError, ValueError):
        return False
    return any(p.name == "lights" or p.kind is p.VAR_KEYWORD for p in params)


def bind_render(render: Callable[..., np.ndarray], name: str) -> Callable[..., np.ndarray]:
    """A camera's `render(exposure_us[, lights])` from a world's `render(name, exposure_us,
    lights=...)`; the `lights` keyword is passed on only when the world's render accepts it."""
    if takes_lights(render):

        def with_lights(exposure_us: float, lights: SimLights | None = None) -> np.ndarray:
            return render(name, exposure_us, lights=lights)

        return with_lights
    return lambda exposure_us: render(name, exposure_us)


@dataclass
class SimCameraFaults:
    fail: bool = False
    silent: bool = False
    corrupt_crc: bool = False
    drop_connection: bool = False
    bad_header: str = ""  # "", "magic", "version" or "length"


@dataclass
class SimCameraConfig:
    """exposure_us: initial exposure; capture_time_s: extra delay per frame (device seconds,
    multiplied by time_scale) on top of the render time; render_in_thread: call render() in a
    worker thread (keeps the loop free) or on the event loop thread (when the renderer reads
    world state that the loop changes)."""

    exposure_us: int = 2000
    capture_time_s: float = 0.0
    time_scale: float = 1.0
    render_in_thread: bool = True


class SimCamera:
    """Serve `render(exposure_us[, lights=SimLights]) -> uint8 (H, W)` on host:port (0: a free
    port, see `port`)."""

    def __init__(
        self,
        render: Callable[..., np.ndarray],
        config: SimCameraConfig | None = None,
        host: str = "127.0.0.1",
        port: int = 0,
    ) -> None:
        self.render = render
        self._render_takes_lights = takes_lights(render)
        self.config = config or SimCameraConfig()
        self.faults = SimCameraFaults()
        self.host = host
        self.port = port
        self.exposure_us = self.config.exposure_us
        self.sequence = 0
        self.requests = 0
        self.last_lights: SimLights | None = None  # of the last frame served
        self._server: asyncio.Server | None = None
        self._writers: set[asyncio.StreamWriter] = set()

    async def start(self) -> None:
        self._server = await asyncio.start_server(
            self._on_client, self.host, self.port, reuse_address=True
        )
        self.port = self._server.sockets[0].getsockname()[1]
        log.info("sim camera serving on %s:%d", self.host, self.port)

    async def stop(self) -> None:
        server, self._server = self._server, None
        if server is None:
            return
        server.close()
        for writer in list(self._writers):
            writer.close()
        await server.wait_closed()

    async def _on_client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._writers.add(writer)
        try:
            while True:
                raw = await reader.readexactly(_REQUEST.size)
                if raw[:4] == b"SCRQ" and struct.unpack(">H", raw[4:6])[0] == 2:
                    raw += await reader.readexactly(_LIGHTS.size)
                if not await self._answer(raw, writer):
                    break
        except (asyncio.IncompleteReadError, ConnectionError, OSError):
            pass
        finally:
            self._writers.discard(writer)
            writer.close()

    async def _answer(self, raw: bytes, writer: asyncio.StreamWriter) -> bool:
        """Answer one request; False closes the connection."""
        self.requests += 1
        magic, version, command, request_id, exposure_us = _REQUEST.unpack(raw[: _REQUEST.size])
        if self.faults.drop_connection:
            self.faults.drop_connection = False
            return False
        if self.faults.silent:
            return True
        lights, reserved = _LIGHTS.unpack(raw[_REQUEST.size :]) if version == 2 else (3, 0)
        if magic != b"SCRQ" or version not in (1, 2) or command != 1:
            text = f"bad request magic={magic!r} version={version} command={command}"
            self._send_error(writer, request_id, STATUS_BAD_REQUEST, text, version)
            await writer.drain()
            return magic == b"SCRQ"  # a wrong magic means the stream is out of step
        if lights & ~BOTH_LIGHTS or reserved:
            text = f"bad request lights={lights:#x} reserved={reserved}"
            self._send_error(writer, request_id, STATUS_BAD_REQUEST, text, version)
            await writer.drain()
            return True
        if lights != BOTH_LIGHTS and not self._render_takes_lights:
            text = f"lights {lights:#x}: this camera's renderer cannot switch its lights"
            self._send_error(writer, request_id, STATUS_CAMERA_FAULT, text, version)
            await writer.drain()
            return True
        if exposure_us:
            self.exposure_us = exposure_us
        if self.faults.fail:
            text = "sensor fault (injected)"
            self._send_error(writer, request_id, STATUS_CAMERA_FAULT, text, version)
            await writer.drain()
            return True
        delay = self.config.capture_time_s * self.config.time_scale
        if delay > 0:
            await asyncio.sleep(delay)
        mode = SimLights(laser=bool(lights & LASER_BIT), ring=bool(lights & RING_BIT))
        kwargs = {"lights": mode} if self._render_takes_lights else {}
        try:
            if self.config.render_in_thread:
                rendered = await asyncio.to_thread(self.render, self.exposure_us, **kwargs)
            else:
                rendered = self.render(self.exposure_us, **kwargs)
            image = np.ascontiguousarray(rendered, dtype=np.uint8)
        except Exception as exc:  # a renderer failure is a camera fault, not a server crash
            log.exception("sim camera render failed")
            text = f"render failed: {exc}"
            self._send_error(writer, request_id, STATUS_CAMERA_FAULT, text, version)
            await writer.drain()
            return True
        if image.ndim != 2:
            text = f"render returned shape {image.shape}, expected (H, W)"
            self._send_error(writer, request_id, STATUS_CAMERA_FAULT, text, version)
            await writer.drain()
            return True
        self.sequence += 1
        self.last_lights = mode
        payload = image.tobytes()
        crc = zlib.crc32(payload) ^ (0xFFFF if self.faults.corrupt_crc else 0)
        height, width = image.shape
        bad = self.faults.bad_header
        header = _RESPONSE.pack(
            b"SCFX" if bad == "magic" else b"SCFR", 9 if bad == "version" else version,
            STATUS_OK, request_id, self.sequence, time.time_ns(), self.exposure_us, width,
            height, 1, 8, len(payload) + (bad == "length"), crc,
        )  # fmt: skip
        if version == 2:
            header += _LIGHTS.pack(lights, 0)
        writer.write(header + payload)
        await writer.drain()
        return True

    @staticmethod
    def _send_error(
        writer: asyncio.StreamWriter, request_id: int, status: int, text: str, version: int = 1
    ) -> None:
        """An error response; a version 2 request gets a version 2 header (lights 0)."""
        payload = text.encode()
        v2 = version == 2
        header = _RESPONSE.pack(
            b"SCFR", 2 if v2 else 1, status, request_id, 0, time.time_ns(), 0, 0, 0, 0, 0,
            len(payload), zlib.crc32(payload),
        )  # fmt: skip
        if v2:
            header += _LIGHTS.pack(0, 0)
        with contextlib.suppress(ConnectionError, OSError):
            writer.write(header + payload)
