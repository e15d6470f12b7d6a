"""The CRTP packet as it travels over cflib's UDP driver: one packet per datagram.

    byte 0      header = (port & 0xF) << 4 | 0x0C | (channel & 0x3)
    bytes 1..N  payload, 0..30 bytes

Bits 2-3 of the header are the legacy "bootloader" bits cflib always sets; a
receiver decodes ``port = header >> 4`` and ``channel = header & 3`` and
ignores them. The header ``0xFF`` (port 15, channel 3) is the null packet that
``scan_interface()`` probes with and that cflib's ``PowerSwitch`` uses to talk
to the power-management MCU.
"""

from __future__ import annotations

from typing import NamedTuple

MAX_PAYLOAD = 30
NULL_HEADER = 0xFF


class Packet(NamedTuple):
    port: int
    channel: int
    payload: bytes


def header(port: int, channel: int) -> int:
    """The header byte cflib itself would produce for ``port``/``channel``."""
    return ((port & 0xF) << 4) | 0x0C | (channel & 0x3)


def encode(port: int, channel: int, payload: bytes = b"") -> bytes:
    """One datagram carrying one CRTP packet; raises ValueError if the payload is too long."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"CRTP payload is {len(payload)} bytes, at most {MAX_PAYLOAD}")
    return bytes((header(port, channel),)) + payload


def decode(datagram: bytes) -> Packet | None:
    """The packet in ``datagram``, or None if it cannot be one (empty or too long)."""
    if not datagram or len(datagram) > MAX_PAYLOAD + 1:
        return None
    head = datagram[0]
    return Packet(head >> 4, head & 0x3, bytes(datagram[1:]))


def is_null(datagram: bytes) -> bool:
    """True for the null packet (header 0xFF): scan probe or power-switch command."""
    return bool(datagram) and datagram[0] == NULL_HEADER
