"""Fleet files for tests: a shipped fleet with every port replaced by a free one."""

from __future__ import annotations

import re
import socket
from pathlib import Path

from scaffold_agents.runtime.net import free_port

ROOT = Path(__file__).resolve().parents[1]
RESERVED_UDP = range(19850, 19860)  # cflib's scan range, and the demo's ports


def free_udp_ports(count: int) -> list[int]:
    ports: list[int] = []
    while len(ports) < count:
        port = free_port(socket.SOCK_DGRAM)
        if port not in RESERVED_UDP and port not in ports:
            ports.append(port)
    return ports


def localized_fleet(name: str, folder: Path, *, append: str = "", replace: dict[str, str] | None = None) -> Path:
    """deploy/<name>.toml with a free router port and free UDP ports, plus ``append``ed TOML."""
    text = (ROOT / "deploy" / f"{name}.toml").read_text()
    router_port = free_port()
    text = text.replace("tcp/127.0.0.1:7447", f"tcp/127.0.0.1:{router_port}")
    uris = re.findall(r"udp://127\.0\.0\.1:(\d+)", text)
    for old, new in zip(uris, free_udp_ports(len(uris))):
        text = text.replace(f"udp://127.0.0.1:{old}", f"udp://127.0.0.1:{new}")
    for old, new in (replace or {}).items():
        assert old in text, old
        text = text.replace(old, new)
    path = folder / f"{name}.toml"
    path.write_text(text + "\n" + append)
    return path
