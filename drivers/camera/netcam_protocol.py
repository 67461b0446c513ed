"""Pure codec of the network camera protocol (docs/protocols.md, "Camera over loopback").

All integers big-endian. Request, 16 bytes: magic `SCRQ`, version u16, command u16, request_id
u32, exposure_us u32. Response: 48-byte header (magic `SCFR`, version, status, request_id,
sequence, timestamp_ns u64, exposure_us, width, height, channels u16, bits u16, payload_len,
crc32 of the payload) followed by payload_len bytes: the image rows top to bottom, or UTF-8 error
text when status is not OK.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum

REQUEST = struct.Struct(">4sHHII")
RESPONSE = struct.Struct(">4sHHIIQIIIHHII")
REQUEST_MAGIC = b"SCRQ"
RESPONSE_MAGIC = b"SCFR"
VERSION = 1


class Command(IntEnum):
    CAPTURE = 1


class Status(IntEnum):
    OK = 0
    CAMERA_FAULT = 1
    BAD_REQUEST = 2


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


def encode_request(request_id: int, exposure_us: int = 0, command: int = Command.CAPTURE) -> bytes:
    """exposure_us 0 keeps the camera's current exposure."""
    return REQUEST.pack(REQUEST_MAGIC, VERSION, command, request_id, exposure_us)


def decode_response_header(data: bytes) -> ResponseHeader:
    """Parse the 48-byte header; ValueError names the field when it is not a valid header."""
    if len(data) != RESPONSE.size:
        raise ValueError(f"header: expected {RESPONSE.size} bytes, got {len(data)}")
    magic, version, *rest = RESPONSE.unpack(data)
    if magic != RESPONSE_MAGIC:
        raise ValueError(f"magic: expected {RESPONSE_MAGIC!r}, got {magic!r}")
    if version != VERSION:
        raise ValueError(f"version: expected {VERSION}, got {version}")
    header = ResponseHeader(*rest)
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


def crc_ok(header: ResponseHeader, payload: bytes) -> bool:
    return zlib.crc32(payload) == header.crc32
