"""CONSOLE 0x0: the firmware's text output, drone to client only (cflib's ``Console`` prints it)."""

from __future__ import annotations

from cflib.crtp.crtpstack import CRTPPort

from scaffold_agents.sim import crtp

CONSOLE_CHANNEL = 0


def packets(text: str) -> list[bytes]:
    """``text`` as console datagrams of at most one CRTP payload each."""
    data = text.encode("ascii")
    return [crtp.encode(CRTPPort.CONSOLE, CONSOLE_CHANNEL, data[k : k + crtp.MAX_PAYLOAD])
            for k in range(0, len(data), crtp.MAX_PAYLOAD)]
