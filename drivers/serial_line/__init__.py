"""Checksummed ASCII line protocol over a serial port (pyserial), shared by tracker and arm.

`codec` is pure (bytes <-> payload text), `transport` moves bytes through pyserial on a reader
thread, `client` matches numbered requests with their replies, `device` is the driver base of a
serial line device. The wire format is in docs/protocols.md, section "Serial line framing".
"""
