"""Pure helpers for Modbus register maps: 16-bit checks and text packed into registers.

Text is ASCII, two characters per register, the first character in the high byte (the byte
that goes first on the wire), registers in ascending address order, padded with 0x00.
"""

from __future__ import annotations

from collections.abc import Sequence


class RegisterMapError(ValueError):
    """Register contents or values that do not fit the documented map; names the field."""


def check_block(registers: Sequence[int], count: int, what: str) -> list[int]:
    """The registers as a list of ints; raises unless exactly `count` values 0..65535."""
    values = list(registers)
    if len(values) != count:
        raise RegisterMapError(f"{what}: {len(values)} registers, expected {count}")
    for i, value in enumerate(values):
        if not isinstance(value, int) or not 0 <= value <= 0xFFFF:
            raise RegisterMapError(f"{what}: register {i} = {value!r} is not a 16-bit value")
    return values


def check_u16(value: int, field: str) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= 0xFFFF:
        raise RegisterMapError(f"{field}: {value!r} is not an unsigned 16-bit value")
    return value


def text_to_registers(text: str, count: int, field: str) -> list[int]:
    """ASCII `text` into `count` registers (high byte first, 0x00 padding)."""
    try:
        raw = text.encode("ascii")
    except UnicodeEncodeError as exc:
        raise RegisterMapError(f"{field}: {text!r} is not ASCII") from exc
    if len(raw) > 2 * count:
        raise RegisterMapError(f"{field}: {len(raw)} characters do not fit {count} registers")
    raw = raw.ljust(2 * count, b"\x00")
    return [(raw[i] << 8) | raw[i + 1] for i in range(0, len(raw), 2)]


def registers_to_text(registers: Sequence[int], field: str) -> str:
    """Inverse of text_to_registers: strips trailing 0x00; raises on non-ASCII or inner NUL."""
    raw = b"".join(check_u16(r, field).to_bytes(2, "big") for r in registers).rstrip(b"\x00")
    if b"\x00" in raw:
        raise RegisterMapError(f"{field}: NUL byte inside the text {raw!r}")
    try:
        return raw.decode("ascii")
    except UnicodeDecodeError as exc:
        raise RegisterMapError(f"{field}: not ASCII: {raw!r}") from exc
