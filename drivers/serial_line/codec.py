"""Pure codec of the serial line framing: `$<payload>*<hh>\\r\\n`.

`hh` is the XOR of every payload byte (the bytes strictly between `$` and `*`), two upper-case
hex digits. The payload is printable ASCII (0x20..0x7E) without `$` and `*`; fields are separated
by `,`. `LineDecoder` turns any byte stream into good payloads and counted errors and never
raises on input bytes.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

START = 0x24  # '$'
STAR = 0x2A  # '*'
CR = 0x0D
LF = 0x0A
MAX_PAYLOAD = 250
"""Longest payload in bytes; a longer frame is a framing error (the decoder resynchronises)."""

_HEX = b"0123456789ABCDEF"


def checksum(payload: bytes) -> int:
    """XOR of all payload bytes (0..255)."""
    value = 0
    for byte in payload:
        value ^= byte
    return value


def _valid_payload_byte(byte: int) -> bool:
    return 0x20 <= byte <= 0x7E and byte not in (START, STAR)


def encode_line(payload: str) -> bytes:
    """Frame one payload: `$` + payload + `*hh` + CRLF. Raises ValueError on a bad payload."""
    try:
        raw = payload.encode("ascii")
    except UnicodeEncodeError as exc:
        raise ValueError(f"payload: not ASCII: {payload!r}") from exc
    if len(raw) > MAX_PAYLOAD:
        raise ValueError(f"payload: {len(raw)} bytes, limit {MAX_PAYLOAD}")
    bad = [chr(b) for b in raw if not _valid_payload_byte(b)]
    if bad:
        raise ValueError(f"payload: forbidden characters {bad!r} in {payload!r}")
    return b"$" + raw + b"*" + f"{checksum(raw):02X}".encode() + b"\r\n"


def encode_fields(fields: list[str]) -> bytes:
    """Frame a list of fields joined by commas; a field may not contain a comma."""
    for i, field in enumerate(fields):
        if "," in field:
            raise ValueError(f"field {i}: contains a comma: {field!r}")
    return encode_line(",".join(fields))


class ErrorKind(StrEnum):
    """Why bytes were rejected; `CHECKSUM` is counted apart from the framing kinds."""

    GARBAGE = "garbage"  # bytes outside a frame (before `$`)
    TRUNCATED = "truncated"  # a new `$` or a line end before the frame was complete
    TOO_LONG = "too_long"  # no `*hh\\r\\n` within MAX_PAYLOAD bytes
    BAD_BYTE = "bad_byte"  # a control or non-ASCII byte inside the payload
    BAD_TRAILER = "bad_trailer"  # the bytes after `*` are not two hex digits and CRLF
    CHECKSUM = "checksum"  # well framed, but the checksum does not match


@dataclass(frozen=True)
class Line:
    """One good frame; `payload` is the text between `$` and `*`."""

    payload: str

    @property
    def fields(self) -> list[str]:
        return self.payload.split(",")


@dataclass(frozen=True)
class FrameError:
    """One rejected run of bytes; `raw` holds (at most 64 of) the rejected bytes."""

    kind: ErrorKind
    raw: bytes

    @property
    def is_checksum(self) -> bool:
        return self.kind is ErrorKind.CHECKSUM


class LineDecoder:
    """Incremental decoder: `feed(bytes)` returns the frames and errors completed by those bytes.

    States: outside a frame, bytes other than CR/LF are garbage (one error per run, resync at
    the next `$`); inside a frame, bytes are collected up to LF and the frame is then checked.
    A `$` inside a frame ends the broken frame (TRUNCATED) and starts a new one. Counters
    `lines`, `framing_errors` and `checksum_errors` accumulate over the decoder's life.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._in_frame = False
        self._in_garbage = False
        self._skipping = False  # after TOO_LONG: drop bytes until the next `$` or LF
        self.lines = 0
        self.framing_errors = 0
        self.checksum_errors = 0

    def reset(self) -> None:
        """Forget a partial frame (e.g. after reconnecting); counters are kept."""
        self._buf.clear()
        self._in_frame = False
        self._in_garbage = False
        self._skipping = False

    def _error(self, kind: ErrorKind, raw: bytes | bytearray) -> FrameError:
        if kind is ErrorKind.CHECKSUM:
            self.checksum_errors += 1
        else:
            self.framing_errors += 1
        return FrameError(kind, bytes(raw[:64]))

    def feed(self, data: bytes) -> list[Line | FrameError]:
        out: list[Line | FrameError] = []
        for byte in data:
            if byte == START:
                if self._in_frame and not self._skipping:
                    out.append(self._error(ErrorKind.TRUNCATED, self._buf))
                self._buf = bytearray(b"$")
                self._in_frame = True
                self._in_garbage = False
                self._skipping = False
                continue
            if not self._in_frame:
                if byte in (CR, LF):
                    self._in_garbage = False
                elif not self._in_garbage:
                    self._in_garbage = True
                    out.append(self._error(ErrorKind.GARBAGE, bytes([byte])))
                continue
            if self._skipping:
                if byte == LF:
                    self._in_frame = False
                    self._skipping = False
                continue
            self._buf.append(byte)
            if byte == LF:
                out.append(self._finish(bytes(self._buf)))
                self._in_frame = False
                self._buf = bytearray()
            elif len(self._buf) >= MAX_PAYLOAD + 6:
                out.append(self._error(ErrorKind.TOO_LONG, self._buf))
                self._skipping = True
                self._buf = bytearray()
        return out

    def _finish(self, frame: bytes) -> Line | FrameError:
        """Check one complete frame `$...\\n`."""
        star = frame.rfind(b"*")
        if star < 0:
            return self._error(ErrorKind.TRUNCATED, frame)
        payload = frame[1:star]
        trailer = frame[star + 1 :]
        if len(trailer) != 4 or trailer[2:] != b"\r\n" or any(c not in _HEX for c in trailer[:2]):
            return self._error(ErrorKind.BAD_TRAILER, frame)
        if not all(_valid_payload_byte(b) for b in payload):
            return self._error(ErrorKind.BAD_BYTE, frame)
        if int(trailer[:2], 16) != checksum(payload):
            return self._error(ErrorKind.CHECKSUM, frame)
        self.lines += 1
        return Line(payload.decode("ascii"))


def parse_float(fields: list[str], index: int, name: str) -> float:
    """Field `index` as a finite float; ValueError names the field on anything else."""
    if index >= len(fields):
        raise ValueError(f"field {name} (#{index}) missing in {','.join(fields)!r}")
    text = fields[index]
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"field {name} (#{index}): not a number: {text!r}") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise ValueError(f"field {name} (#{index}): not finite: {text!r}")
    return value


def parse_int(fields: list[str], index: int, name: str) -> int:
    """Field `index` as a decimal integer; ValueError names the field on anything else."""
    if index >= len(fields):
        raise ValueError(f"field {name} (#{index}) missing in {','.join(fields)!r}")
    text = fields[index]
    if not text or not (text.isdigit() or (text[0] == "-" and text[1:].isdigit())):
        raise ValueError(f"field {name} (#{index}): not an integer: {text!r}")
    return int(text)
