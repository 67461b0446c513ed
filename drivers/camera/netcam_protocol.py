"""Pure codec of the network camera protocol (docs/protocols.md, "Camera over loopback").

All integers big-endian. Version 1 request, 16 bytes: magic `SCRQ`, version u16, command u16,
request_id u32, exposure_us u32. Version 2 request, 20 bytes: the same, then lights u16 (bit 0
laser lines on, bit 1 ring light on) and reserved u16 (0). Response: 48-byte header (magic
`SCFR`, version, status, request_id, sequence, timestamp_ns u64, exposure_us, width, height,
channels u16, bits u16, payload_len, crc32 of the payload); a version 2 response adds lights u16
and reserved u16 (52 bytes); then payload_len bytes: the image rows top to bottom, or UTF-8
error text when status is not OK.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum, IntFlag

REQUEST = struct.Struct(">4sHHII")
REQUEST_V2_TAIL = struct.Struct(">HH")  # lights, reserved
RESPONSE = struct.Struct(">4sHHIIQIIIHHII")
RESPONSE_V2_TAIL = struct.Struct(">HH")  # lights used for the frame, reserved
REQUEST_MAGIC = b"SCRQ"
RESPONSE_MAGIC = b"SCFR"
VERSION = 1
VERSION_LIGHTS = 2
VERSIONS = (VERSION, VERSION_LIGHTS)


class Command(IntEnum):
    CAPTURE = 1


class Status(IntEnum):
    OK = 0
    CAMERA_FAULT = 1
    BAD_REQUEST = 2


class LightBits(IntFlag):
    """Bits of the `lights` field; a version 1 request means both on."""

    LASER = 1
    RING = 2


ALL_LIGHTS = LightBits.LASER | LightBits.RING


@dataclass(frozen=True)
class ResponseHeader:
    status: int
    request_id: int
    sequence: int
    timestamp_ns: int
    exposure_us: int
    width: int
    height: int
    channels: int
    bits: int
    payload_len: int
    crc32: int
    version: int = VERSION
    lights: int = ALL_LIGHTS  # version 1: the camera's lights, both on


def encode_request(
    request_id: int,
    exposure_us: int = 0,
    command: int = Command.CAPTURE,
    lights: int | None = None,
) -> bytes:
    """exposure_us 0 keeps the camera's current exposure; lights None sends a version 1 request
    (the camera's lights as they are: both on), else a version 2 request with these bits."""
    if lights is None:
        return REQUEST.pack(REQUEST_MAGIC, VERSION, command, request_id, exposure_us)
    if lights & ~int(ALL_LIGHTS):
        raise ValueError(f"lights: only bits 0 (laser) and 1 (ring) are defined, got {lights:#x}")
    head = REQUEST.pack(REQUEST_MAGIC, VERSION_LIGHTS, command, request_id, exposure_us)
    return head + REQUEST_V2_TAIL.pack(lights, 0)


def decode_response_header(data: bytes | bytearray) -> ResponseHeader:
    """Parse the 48-byte common header; ValueError names the field when it is not valid.

    A version 2 header is completed by `decode_response_tail` on the next 4 bytes.
    """
    if len(data) != RESPONSE.size:
        raise ValueError(f"header: expected {RESPONSE.size} bytes, got {len(data)}")
    magic, version, *rest = RESPONSE.unpack(data)
    if magic != RESPONSE_MAGIC:
        raise ValueError(f"magic: expected {RESPONSE_MAGIC!r}, got {magic!r}")
    if version not in VERSIONS:
        raise ValueError(f"version: expected one of {VERSIONS}, got {version}")
    header = ResponseHeader(*rest, version=version)  # type: ignore[misc]  # rest: the 11 fields before version
    if header.status == Status.OK:
        if header.channels != 1 or header.bits != 8:
            raise ValueError(
                f"channels/bits: only mono8 is defined, got {header.channels}/{header.bits}"
            )
        if header.payload_len != header.width * header.height:
            raise ValueError(
                f"payload_len: {header.payload_len} != width {header.width}"
                f" x height {header.height}"
            )
    return header


def decode_response_tail(header: ResponseHeader, data: bytes | bytearray) -> ResponseHeader:
    """Add the version 2 tail (lights, reserved) to a header; ValueError names the field."""
    if len(data) != RESPONSE_V2_TAIL.size:
        raise ValueError(f"tail: expected {RESPONSE_V2_TAIL.size} bytes, got {len(data)}")
    lights, reserved = RESPONSE_V2_TAIL.unpack(data)
    if lights & ~int(ALL_LIGHTS):
        raise ValueError(f"lights: undefined bits in {lights:#x}")
    if reserved != 0:
        raise ValueError(f"reserved: expected 0, got {reserved}")
    return ResponseHeader(**{**header.__dict__, "lights": lights})


def crc_ok(header: ResponseHeader, payload: bytes | bytearray) -> bool:
    return zlib.crc32(payload) == header.crc32
