"""A fleet file made runnable beside others on one machine: every port replaced by a free one.

Used by the tests and by ``scaffold bench faults``: each launch gets its own router
port and its own UDP ports for the simulated Crazyflies, so that runs never meet.
"""

from __future__ import annotations

import re
import socket
from pathlib import Path

from scaffold_agents.runtime.net import free_port

# cflib's scan range and the demo's ports: a localized fleet never takes these.
RESERVED_UDP = range(19850, 19860)
_ROUTER = re.compile(r"tcp/127\.0\.0\.1:(\d+)")
_UDP = re.compile(r"udp://127\.0\.0\.1:(\d+)")


def free_udp_ports(count: int) -> list[int]:
    """``count`` distinct UDP ports free on 127.0.0.1, outside :data:`RESERVED_UDP`."""
    ports: list[int] = []
    while len(ports) < count:
        port = free_port(socket.SOCK_DGRAM)
        if port not in RESERVED_UDP and port not in ports:
            ports.append(port)
    return ports


def localize_text(text: str, replace: dict[str, str] | None = None) -> str:
    """``text`` (a fleet file) with its loopback router port and its robots' UDP ports made free,
    then every ``replace`` key (which must occur) replaced by its value."""
    for router_port in sorted(set(_ROUTER.findall(text))):
        text = text.replace(f"tcp/127.0.0.1:{router_port}", f"tcp/127.0.0.1:{free_port()}")
    uris = _UDP.findall(text)
    for udp_port, free in zip(uris, free_udp_ports(len(uris))):
        text = text.replace(f"udp://127.0.0.1:{udp_port}", f"udp://127.0.0.1:{free}")
    for old, new in (replace or {}).items():
        if old not in text:
            raise ValueError(f"{old!r} does not occur in the fleet file")
        text = text.replace(old, new)
    return text


def localize_file(source: Path, out: Path, *, append: str = "", replace: dict[str, str] | None = None) -> Path:
    """Write ``source`` localized (plus ``append``ed TOML) to ``out``; returns ``out``."""
    out.write_text(localize_text(source.read_text(), replace) + "\n" + append)
    return out
