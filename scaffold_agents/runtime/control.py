"""Fault-injection controls: one JSON object per UDP datagram, on a loopback port.

The simulated lab (``[sim] control_port``) and the delay proxy (a link's
``control_port``) take orders this way from ``scaffold bench faults`` and the
tests: hide a body from the mocap, lose CRTP packets, raise a link's delay for
a while. Each request is answered with ``{"ok": true, ...}`` or ``{"ok": false,
"error": "..."}`` to its sender. Only 127.0.0.1 is ever bound: the port must
not be reachable from another machine, as it can make a drone fall.
"""

from __future__ import annotations

import json
import math
import socket
from typing import Any

MAX_DATAGRAM = 4096
HOST = "127.0.0.1"


class ControlError(ValueError):
    """A request that cannot be carried out; its text goes back to the sender."""


def decode(datagram: bytes) -> dict[str, Any]:
    """The request in ``datagram``: a JSON object with an ``op`` string (ControlError otherwise)."""
    try:
        request = json.loads(datagram.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise ControlError("not a JSON object") from None
    if not isinstance(request, dict) or not isinstance(request.get("op"), str):
        raise ControlError('expected a JSON object with an "op" string')
    return request


def number(request: dict[str, Any], name: str, low: float, high: float) -> float:
    """``request[name]`` as a finite number in [low, high] (ControlError otherwise)."""
    value = request.get(name)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or not low <= value <= high:
        raise ControlError(f"{name!r} must be a number in [{low:g}, {high:g}], not {value!r}")
    return float(value)


def answer(ok: bool, **fields: Any) -> bytes:
    return json.dumps({"ok": ok, **fields}, separators=(",", ":")).encode()


def bind(port: int) -> socket.socket:
    """A non-blocking UDP socket on 127.0.0.1:``port``."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((HOST, port))
    except OSError:
        sock.close()
        raise
    sock.setblocking(False)
    return sock


def send(port: int, request: dict[str, Any], timeout_s: float = 2.0) -> dict[str, Any]:
    """Send ``request`` to 127.0.0.1:``port`` and return the answer (ControlError if none or refused)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(timeout_s)
        sock.sendto(json.dumps(request).encode(), (HOST, port))
        try:
            reply = json.loads(sock.recv(MAX_DATAGRAM))
        except (OSError, ValueError) as exc:
            raise ControlError(f"no answer from the control port {port} to {request}: {exc}") from None
    if not reply.get("ok"):
        raise ControlError(f"control port {port} refused {request}: {reply.get('error')}")
    return reply
